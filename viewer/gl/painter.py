"""A texture drawn over the view rectangle (``screen.vert`` + ``overlay.frag``): one program for the
pictures the viewer keeps (the IC view, the kept render of :mod:`cbm.viewer.view_cache`)."""

from __future__ import annotations

import moderngl

from cbm.viewer.gl.shaders import ShaderLoader, build_program

VERTEX_SHADER = "screen.vert"
FRAGMENT_SHADER = "overlay.frag"


class TexturePainter:
    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        loader = ShaderLoader()
        self.program = build_program(ctx, loader.load(VERTEX_SHADER), loader.load(FRAGMENT_SHADER), FRAGMENT_SHADER)
        self.vao = ctx.vertex_array(self.program.gl, [])  # screen.vert needs no vertex buffers

    def draw(
        self, texture: moderngl.Texture, target: moderngl.Framebuffer, origin: tuple[int, int], size: tuple[int, int]
    ) -> None:
        """``texture`` stretched over the viewport at ``origin`` (GL, y up) of ``size`` in ``target``."""
        target.use()
        target.viewport = (*origin, *size)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        texture.use(0)
        self.program["u_image"] = 0
        self.program["u_origin"] = (int(origin[0]), int(origin[1]))
        self.program["u_size"] = (int(size[0]), int(size[1]))
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release(self) -> None:
        self.vao.release()
        self.program.release()
