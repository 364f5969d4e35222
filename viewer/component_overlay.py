"""The viewer's independent-components view: one component of what is on screen, drawn in grey."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import moderngl
import numpy as np

from cbm.viewer.gl.painter import TexturePainter

#: seconds between two separations of the IC view while the view keeps changing (dragged or
#: animated lights): the picture lags a little instead of the UI stalling on every frame
IC_INTERVAL = 0.2


class ComponentOverlay:
    """The IC view: independent component ``state.ic_view`` of the rendered view (FastICA of its
    display R, G, B, :func:`cbm.fitting.text.applications.component_view`), uploaded as a one-channel
    float texture and drawn over the view rectangle in place of the render.

    The separation is cached by a key of everything the view depends on (mode, component, exposure,
    lights, camera, geometry, size, model) and redone when the key changes, at most once per
    ``interval`` seconds while the view keeps changing (0: every changed frame, as scripted runs
    use); choosing another component or resizing is shown at once.
    """

    def __init__(self, painter: TexturePainter, interval: float = IC_INTERVAL) -> None:
        self.ctx = painter.ctx
        self.painter = painter
        self.interval = interval
        self.texture: moderngl.Texture | None = None
        self.key: tuple | None = None
        self.grey: np.ndarray | None = None  # (H, W) float32 0..1, row 0 at the top: what is shown
        self.index = -1
        self.computed_at = -math.inf

    def update(
        self, key: tuple, size: tuple[int, int], render: Callable[[], tuple[np.ndarray, np.ndarray]], index: int
    ) -> None:
        """Separate again if ``key`` changed (and ``interval`` has passed, or the size changed).
        ``render`` gives the view (H, W, 3) uint8 and where the model covers it (H, W) bool: only
        those pixels are separated; the background stays black."""
        now = time.perf_counter()
        if key == self.key:
            return
        # throttle only a view that keeps changing; a new component or size is shown at once
        if (
            self.grey is not None
            and self.grey.shape == size[::-1]
            and index == self.index
            and now - self.computed_at < self.interval
        ):
            return
        from cbm.fitting.text.applications import component_view

        image, covered = render()
        grey = component_view(image.astype(np.float32) / 255.0, index, mask=covered)
        self.key, self.index, self.grey, self.computed_at = key, index, grey, time.perf_counter()
        if self.texture is None or self.texture.size != size:
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture(size, 1, dtype="f4")
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.texture.swizzle = "RRR1"  # one channel, drawn grey
        self.texture.write(np.ascontiguousarray(grey[::-1]).tobytes())  # GL rows go bottom up

    def draw(self, target: moderngl.Framebuffer, origin: tuple[int, int], size: tuple[int, int]) -> None:
        if self.texture is not None:
            self.painter.draw(self.texture, target, origin, size)

    def release(self) -> None:
        if self.texture is not None:
            self.texture.release()
        self.texture = None
