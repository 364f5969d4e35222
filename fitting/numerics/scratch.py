"""Arrays a fit fills and reads in row bands, held in memory or spilled to memory-mapped files.

A 6000x6000 capture's stack is 2.6 GB and its fitted channels 5 GB of float32: held in memory
together, with the fit's own work, a 50-megapixel fit needs three times its stack.  A spilling
:class:`Scratch` puts those arrays in files of a temporary folder instead (``np.memmap``), and the
fit hands each band's pages back to the system once it is done with them (:func:`release`:
``madvise(MADV_DONTNEED)``, which for a shared file mapping drops the pages from the process and
keeps their data in the file), so resident memory stays at a few bands however large the image.
A plain :class:`Scratch` (``spill=False``) is ``np.empty``, and :func:`release` (or
:func:`release_band`) is a no-op on its arrays: small fits pay nothing.
"""

from __future__ import annotations

import mmap
import os
import shutil
import tempfile
import threading
from pathlib import Path

import numpy as np

from cbm.fitting.core.errors import CbmError

_PAGE = mmap.PAGESIZE
#: scratch folders are named cbm-scratch-<pid>-<random>: a folder whose process is gone (killed: a
#: batch worker, an out-of-memory kill) is removed by the next fit that spills there
PREFIX = "cbm-scratch-"


def remove_orphans(folder: str | Path | None = None) -> int:
    """Remove the scratch folders under ``folder`` (default: the temporary folder) of processes
    that no longer run; the count removed."""
    base = Path(folder) if folder is not None else Path(tempfile.gettempdir())
    removed = 0
    try:
        entries = list(base.glob(f"{PREFIX}*-*"))
    except OSError:
        return 0
    for d in entries:
        pid = d.name[len(PREFIX) :].split("-", 1)[0]
        if not pid.isdigit() or _alive(int(pid)):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed += 1
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _mmap_of(arr: np.ndarray) -> mmap.mmap | None:
    """The ``mmap`` under an array (any view of a ``np.memmap``); None for arrays in memory."""
    a = arr
    while isinstance(a, np.ndarray):
        mm = getattr(a, "_mmap", None)
        if mm is not None:
            return mm
        a = a.base
    return None


def release(arr: np.ndarray, r0: int, r1: int) -> None:
    """Hand back the pages under rows [r0, r1) of ``arr`` (axis 0; any view of a memory-mapped
    array): their data stays in the file, and reading them again maps it back in.  A no-op for
    arrays in memory."""
    mm = _mmap_of(arr)
    if mm is None or r1 <= r0 or arr.size == 0:
        return
    origin = np.frombuffer(mm, np.uint8).__array_interface__["data"][0]  # where the mapping starts
    start = arr.__array_interface__["data"][0] - origin
    first = start + r0 * arr.strides[0]
    last = start + (r1 - 1) * arr.strides[0] + sum((n - 1) * abs(s) for n, s in zip(arr.shape[1:], arr.strides[1:]))
    lo = max(0, (first // _PAGE) * _PAGE)
    hi = min(len(mm), -(-(last + arr.itemsize) // _PAGE) * _PAGE)
    if hi > lo:
        mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)


def release_band(stack: np.ndarray, r0: int, r1: int) -> None:
    """:func:`release` rows [r0, r1) of every light of an (N, H, ...) stack (axis 1); nothing to do,
    and no loop over lights, for a stack in memory (every tile of every fit calls this)."""
    if _mmap_of(stack) is None:
        return
    for k in range(stack.shape[0]):
        release(stack[k], r0, r1)


class Scratch:
    """Makes the big arrays of one fit: in memory, or (``spill``) in files of a temporary folder
    under ``folder`` (default: the system's temporary folder), removed by :meth:`close`."""

    def __init__(self, spill: bool = False, folder: str | Path | None = None):
        self.spill = spill
        self._dir: Path | None = None
        self._folder = folder
        self._count = 0
        self._lock = threading.Lock()  # fits make arrays from their thread pools

    def empty(self, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        if not self.spill:
            return np.empty(shape, dtype)
        with self._lock:
            return self._file_array(shape, dtype)

    def _file_array(self, shape: tuple[int, ...], dtype) -> np.ndarray:
        if self._dir is None:
            remove_orphans(self._folder)
            try:
                self._dir = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-", dir=self._folder))
            except OSError as exc:
                from cbm.fitting.core.atomic import os_error_text

                where = self._folder or tempfile.gettempdir()
                raise CbmError(
                    f"cannot make a scratch folder: {os_error_text(exc, where)}; give --scratch DIR, a folder with room"
                ) from None
        self._count += 1
        try:
            return np.memmap(self._dir / f"a{self._count}.bin", dtype=dtype, mode="w+", shape=shape)
        except OSError as exc:
            raise CbmError(
                f"{self._dir}: cannot make a {np.prod(shape) * np.dtype(dtype).itemsize / 1e9:.1f} GB scratch file "
                f"({exc.strerror or exc}); free disk space there or give another folder (--scratch DIR)"
            ) from None

    def close(self) -> None:
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def __enter__(self) -> Scratch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
