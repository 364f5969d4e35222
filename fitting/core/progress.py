"""A small progress bar on stderr for long work (fits, simulation, benchmarks).

Silent when stderr is not a terminal unless ``force`` is set, so logs and tests stay clean.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator

_watch = threading.local()


@contextlib.contextmanager
def listen(listener: Callable[[str, int, int], None]) -> Iterator[None]:
    """Call ``listener(label, done, total)`` whenever a Progress of this thread starts or moves
    (shown or not): how a window shows the progress of the step running, of work it runs in a
    thread of its own."""
    previous = getattr(_watch, "listener", None)
    _watch.listener = listener
    try:
        yield
    finally:
        _watch.listener = previous


class Progress:
    """``with Progress(total, "fitting") as p: ... p.advance(n)``; a step of work that a listener
    (:func:`listen`) hears of as it starts and as it advances, drawn on stderr if ``enabled``."""

    def __init__(self, total: int, label: str, enabled: bool | None = None, width: int = 28):
        self.total = max(int(total), 1)
        self.label = label
        self.done = 0
        self.width = width
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._start = time.perf_counter()
        self._last = 0.0

    def __enter__(self) -> Progress:
        self._tell()
        self._draw(force=True)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.enabled:
            if exc_type is None:
                self.done = self.total
                self._draw(force=True)
            sys.stderr.write("\n")
            sys.stderr.flush()

    def advance(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        self._tell()
        self._draw()

    def _tell(self) -> None:
        """Tell this thread's listener (:func:`listen`) where this step is."""
        listener = getattr(_watch, "listener", None)
        if listener is not None:
            listener(self.label, self.done, self.total)

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        frac = self.done / self.total
        bar = "#" * int(frac * self.width) + "-" * (self.width - int(frac * self.width))
        elapsed = now - self._start
        sys.stderr.write(f"\r{self.label:<14} [{bar}] {self.done}/{self.total} {elapsed:6.1f}s")
        sys.stderr.flush()
