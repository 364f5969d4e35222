"""Row bands fitted on a thread pool.

numpy, OpenCV and BLAS release the GIL inside their loops, and every band of a fit is independent,
so threads (not processes: no copies of the stack) share the cores.  Results come back in band
order, so consumers stay sequential and deterministic.  While the pool runs, BLAS is held to one
thread per band: its own threads on top would oversubscribe the cores, and the fit is slower with
both than with either alone (measured: docs/results.md, 'Choices in the code').
"""

from __future__ import annotations

import os
import sys
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from threadpoolctl import ThreadpoolController

from cbm.fitting.core.errors import CbmError

T = TypeVar("T")
R = TypeVar("R")


def workers() -> int:
    """Threads to use: the ``CBM_THREADS`` environment variable, else the usable cores."""
    env = os.environ.get("CBM_THREADS")
    if env:
        if not env.strip().isdigit():
            raise CbmError(f"CBM_THREADS={env!r}: give a whole number of threads, e.g. CBM_THREADS=2")
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_controller: tuple[int, ThreadpoolController] | None = None


def _one_blas_thread():
    """BLAS held to one thread while the pool runs: threadpoolctl's controller of the BLAS libraries
    loaded, made again only where modules (and with them shared libraries) were loaded since its
    last scan.  The scan takes 2 ms; the limit 0.1, and a small fit starts dozens of pools."""
    global _controller
    loaded = len(sys.modules)
    if _controller is None or _controller[0] != loaded:
        _controller = (loaded, ThreadpoolController())
    return _controller[1].limit(limits=1, user_api="blas")


def ordered_map(fn: Callable[[T], R], items: Iterable[T], threads: int | None = None) -> Iterator[R]:
    """``map(fn, items)`` on ``threads`` threads (default :func:`workers`), in order, with at
    most two items per thread in flight (bounded memory)."""
    threads = threads or workers()
    if threads <= 1:
        yield from map(fn, items)
        return
    with _one_blas_thread(), ThreadPoolExecutor(threads) as pool:
        pending: deque = deque()
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= 2 * threads:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def fit_bands(
    bands: list[tuple[int, int]],
    fit_band: Callable[[tuple[int, int]], tuple[float, int]],
    label: str,
    progress: bool | None = None,
) -> float:
    """Run ``fit_band`` over row ``bands`` on the pool with a progress bar of ``label``; each call
    fits its band in place and returns (sum of squared residuals, samples); returns the RMSE."""
    from cbm.fitting.core.progress import Progress

    sse, count = 0.0, 0
    with Progress(bands[-1][1] - bands[0][0] if bands else 0, label, progress) as bar:
        for (r0, r1), (e, n) in zip(bands, ordered_map(fit_band, bands)):
            sse += e
            count += n
            bar.advance(r1 - r0)
    return float((sse / max(count, 1)) ** 0.5)


def halo_bands(height: int, rows: int, halo: int) -> Iterator[tuple[int, int, int, int]]:
    """(r0, r1, a0, a1): bands [r0, r1) of ``rows`` rows top to bottom, each with the rows [a0, a1)
    a filter of ``halo`` rows each side reads (clipped to the image), so that filtering [a0, a1) and
    keeping its rows r0 - a0 .. r1 - a0 gives what filtering the whole image gives there."""
    for r0 in range(0, height, rows):
        r1 = min(height, r0 + rows)
        yield r0, r1, max(0, r0 - halo), min(height, r1 + halo)
