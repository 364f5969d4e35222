"""Atomic writes: an output file appears whole under its name, or not at all.

:func:`os_error_text` is the one place that words an :class:`OSError` on an input or output path
for people (``file name too long``, ``is a folder``, ``disk full`` ...); the CLI prints it as a
``cbm:`` error for every command.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cbm.fitting.core.errors import CbmError

#: errno -> what is wrong with the path, in words
OS_ERROR_WORDS = {
    errno.ENAMETOOLONG: "file name too long (the system allows 255 bytes a name)",
    errno.EISDIR: "is a folder, not a file",
    errno.ENOTDIR: "a parent of it is a file, not a folder",
    errno.EEXIST: "already exists",
    errno.EACCES: "not allowed (check the permissions)",
    errno.EPERM: "not allowed (check the permissions)",
    errno.EROFS: "not writable: a read-only file system",
    errno.ENOSPC: "disk full",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large for this file system",
    errno.ENOENT: "not found",
    errno.ELOOP: "too many levels of symbolic links",
    errno.EIO: "input/output error (a failing disk or a lost network share?)",
}


def os_error_text(exc: OSError, path: str | os.PathLike | None = None) -> str:
    """``<path>: <what is wrong>`` for an OS error on ``path`` (default: the error's own file name)."""
    where = path if path is not None else (exc.filename if exc.filename is not None else exc.filename2)
    what = OS_ERROR_WORDS.get(exc.errno) or (exc.strerror or str(exc)).lower()
    if exc.errno == errno.EEXIST and where is not None:  # mkdir: a file in the way, or the folder is there
        try:
            what = "is a file, where a folder is needed" if Path(where).is_file() else "already exists"
        except OSError:
            pass
    return f"{where}: {what}" if where is not None else what


def _check_target(path: Path) -> None:
    """Refuse, before anything is written, an output path that is a folder or lies under a file."""
    if path.is_dir():
        raise CbmError(f"{path}: is a folder; give the name of the file to write")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CbmError(f"{path}: a parent of it, {parent}, is a file, not a folder")
            break


def _publish(tmp: Path, path: Path, replace: bool) -> None:
    """Put the finished ``tmp`` in place under ``path`` in one step: over a file there, or with
    ``replace`` False only where there is none (a hard link, which the system refuses onto an
    existing name; where the file system has no hard links, a check just before the rename)."""
    if replace:
        os.replace(tmp, path)
        return
    kept = CbmError(f"{path}: already exists; left as it was, not replaced")
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise kept from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        if path.exists():
            raise kept from None
        os.replace(tmp, path)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, replace: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; put it in place under ``path`` only if the block
    succeeds, over a file there only with ``replace`` (else a :class:`CbmError` says it exists and
    the file there stays as it was).

    OS errors on the output (a name too long, no permission, disk full) raise :class:`CbmError`
    naming ``path``."""
    path = Path(path)
    try:
        _check_target(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:64]}.", suffix=path.suffix[:32], dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise CbmError(os_error_text(exc, path)) from None
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
            # mkstemp makes the file private (0600); give it the mode a plain open() would have
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp_path, 0o666 & ~umask)
            _publish(tmp_path, path, replace)
        except OSError as exc:
            if exc.filename not in (None, str(tmp_path), tmp_path) and exc.filename2 is None:
                raise  # an error on another file (one the block reads): not ours to word
            raise CbmError(os_error_text(exc, path)) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


@contextlib.contextmanager
def atomic_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``folder``; when the block succeeds it is renamed to
    ``folder``, replacing a folder there whole (the caller has checked that it may be replaced);
    when it fails, nothing changes.  The folder gets the mode a plain mkdir would give it."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name[:64]}.", suffix=".tmp", dir=folder.parent))
    old = None
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private
        if folder.is_dir() and any(folder.iterdir()):
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name[:64]}.", suffix=".old", dir=folder.parent))
            os.replace(folder, old)  # onto the empty folder just made
        os.replace(tmp, folder)  # a new name, or an empty folder
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def output_bytes(path: str | os.PathLike) -> int:
    """The size of an output: a file's bytes, or those of every file under a folder (a relight or
    web folder); 0 where there is nothing."""
    path = Path(path)
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size if path.is_file() else 0
