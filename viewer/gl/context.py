"""Headless OpenGL contexts: Mesa's EGL (llvmpipe without a GPU) or the GPU's driver.

The render core takes any moderngl context; this module makes the standalone one used by the
headless renderer, the benchmarks and the tests, and names the machine's GL renderer.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import moderngl

from cbm.fitting.core.errors import CbmError

#: Debian/Ubuntu packages that provide headless EGL + OpenGL (Mesa llvmpipe when there is no GPU)
GL_PACKAGES = ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "libgl1")
#: the shaders are GLSL 3.30 core
REQUIRED_GL = 330


def create_context() -> moderngl.Context:
    """A standalone EGL context of at least OpenGL 3.3 core.

    Raises :class:`CbmError` with a one-line message naming the packages to install when the
    system has no usable EGL/GL stack.
    """
    try:
        return moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL)
    except Exception as exc:  # glcontext raises bare Exceptions for missing libraries or drivers
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise CbmError(
            f"cannot create a headless OpenGL {REQUIRED_GL // 100}.{REQUIRED_GL % 100 // 10} context "
            f"({reason}); install the EGL/GL stack: sudo apt-get install -y {' '.join(GL_PACKAGES)}"
        ) from None


@contextlib.contextmanager
def standalone() -> Iterator[moderngl.Context]:
    """:func:`create_context` for the length of a ``with`` block, released after it.

    Front ends call it as ``context.standalone()`` (through the module) so that tests can hand
    them the session's one context instead.
    """
    ctx = create_context()
    try:
        yield ctx
    finally:
        ctx.release()


def renderer_name(ctx: moderngl.Context) -> str:
    """The GL renderer string: 'llvmpipe (LLVM ...)' for Mesa's CPU rasteriser, else the GPU."""
    return str(ctx.info["GL_RENDERER"])


def describe(ctx: moderngl.Context) -> str:
    """One line naming renderer, GL version and vendor, for logs and benchmark headings."""
    info = ctx.info
    return f"{info['GL_RENDERER']}; OpenGL {info['GL_VERSION']}; {info['GL_VENDOR']}"
