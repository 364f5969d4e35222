"""The view drawn last, kept in a texture: a frame in which nothing the view depends on changed
(typing in a field, hovering, a panel opening) draws it again instead of rendering the model; while
a light or the camera is dragged and a full render takes longer than the drag's budget, the view
is rendered at a reduced size and drawn stretched, then at full size once the drag ends.

On llvmpipe a full frame of the bundled sample at the default window size costs about 50 ms; a
panel-only frame drawn from this cache costs a few. Keyed by everything the render depends on
(:meth:`cbm.viewer.app.App.view_key`).
"""

from __future__ import annotations

import moderngl

from cbm.viewer.gl.painter import TexturePainter


class ViewCache:
    def __init__(self, painter: TexturePainter) -> None:
        self.ctx = painter.ctx
        self.painter = painter
        self.texture: moderngl.Texture | None = None
        self.fbo: moderngl.Framebuffer | None = None
        self.key: tuple | None = None

    def target(self, key: tuple, size: tuple[int, int], scale: float = 1.0) -> moderngl.Framebuffer | None:
        """The framebuffer to render the view into when ``key`` changed (None: the kept one holds);
        ``scale`` < 1 renders fewer pixels (drawn stretched over the view: a drag's quick frames)."""
        size = (max(1, round(size[0] * scale)), max(1, round(size[1] * scale)))
        key = (key, size)
        if key == self.key:  # (release() forgets the key with the texture)
            return None
        if self.texture is None or self.texture.size != size:
            self.release()
            self.texture = self.ctx.texture(size, 4)
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.fbo = self.ctx.framebuffer([self.texture], self.ctx.depth_renderbuffer(size))
        self.key = key
        return self.fbo

    def forget(self) -> None:
        """The next frame renders again (the last render failed, or its input is not in the key)."""
        self.key = None

    @property
    def size(self) -> tuple[int, int] | None:
        """The size the kept view was rendered at (the view's, or less during a drag)."""
        return None if self.texture is None else self.texture.size

    def draw(self, target: moderngl.Framebuffer, origin: tuple[int, int], size: tuple[int, int]) -> None:
        self.painter.draw(self.texture, target, origin, size)

    def release(self) -> None:
        """Free the texture and framebuffer (drawing again makes new ones)."""
        depth = self.fbo.depth_attachment if self.fbo is not None else None
        for obj in (self.fbo, depth, self.texture):
            if obj is not None:
                obj.release()
        self.fbo = self.texture = None
        self.key = None
