"""Writing files so that a reader never sees half of one, and a planted link is never followed.

Every file appell writes goes through these helpers: the data is written to a new file with
a temporary name in the destination's folder (created with ``O_CREAT | O_EXCL | O_NOFOLLOW``,
so the temporary name cannot be a link either) and renamed over the destination
(:func:`os.replace`). The destination is therefore either the previous file or the complete
new one, also when the writer raises or the process is killed in the middle; a symbolic link
at the destination is *replaced* by the new file, and the file it pointed to is untouched.
A writer that raises leaves no temporary file behind; a process that is killed leaves one,
named ``.NAME.PID.HEX.tmp[SUFFIX]`` (:func:`is_temp_name`), which the next writer holding the
folder's lock removes (:func:`remove_stale_temps`).

* :func:`atomic_write_bytes`, :func:`atomic_write_text`: a whole file at once;
* :func:`atomic_open`: a file object for writers that take one (``json.dump``, ``csv``,
  pandas ``to_csv``/``to_parquet``, numpy ``savez``/``savetxt``, matplotlib ``savefig``);
* :func:`atomic_path`: a temporary *path* for tools that open the file themselves (pyarrow,
  matplotlib's animation writers, ffmpeg), with the suffix they pick the format from;
* :func:`exclusive_lock`: the lock file of an output folder (``DIR/.lock``).

A new regular file gets the permissions ``open(path, "w")`` would give it (``0o666`` less the
umask), or those of the regular file it replaces; ``permissions=`` sets them (``0o600``
for the caches whose files are imported or unpickled).
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = [
    "LockBusyError",
    "atomic_open",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "exclusive_lock",
    "is_temp_name",
    "remove_stale_temps",
]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
#: ``.NAME.PID.HEX.tmp`` with an optional format suffix (``.gif``, ``.png``): see :func:`_temp_path`.
_TEMP_RE = re.compile(r"^\..+\.\d+\.[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]{1,8})?$")


def _temp_path(path: Path, suffix: str = "") -> Path:
    """A new name beside ``path`` that no other writer (thread or process) picks."""
    return path.with_name(f".{path.name[:80]}.{os.getpid()}.{secrets.token_hex(4)}.tmp{suffix}")


def is_temp_name(name: str) -> bool:
    """Whether ``name`` is the name of a temporary file of these helpers."""
    return _TEMP_RE.match(name) is not None


def remove_stale_temps(folder: str | Path) -> list[Path]:
    """Remove the temporary files that killed writers left in ``folder``; the removed paths.

    Call it only while holding the folder's lock (:func:`exclusive_lock`): the temporary
    file of a live writer looks the same as a dead one's.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return []
    for entry in entries:
        if is_temp_name(entry.name) and not entry.is_dir(follow_symlinks=False):
            Path(entry.path).unlink(missing_ok=True)
            removed.append(Path(entry.path))
    return removed


def _create(tmp: Path, mode: int) -> int:
    # O_EXCL: a new file, never an existing one or a link (O_EXCL does not follow links)
    return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, mode)


def _new_mode(path: Path, permissions: int | None) -> int | None:
    """Permission bits of the new file: ``permissions``, else those of the regular file it replaces (None: default)."""
    if permissions is not None:
        return permissions
    try:
        info = os.lstat(path)
    except OSError:
        return None
    return stat.S_IMODE(info.st_mode) if stat.S_ISREG(info.st_mode) else None


def _finish(tmp: Path, path: Path, permissions: int | None, fsync: bool) -> None:
    """Set the permissions, optionally flush to disk, and rename ``tmp`` over ``path``."""
    keep = _new_mode(path, permissions)
    if keep is not None:
        os.chmod(tmp, keep)
    if fsync:
        fd = os.open(tmp, os.O_RDONLY | _NOFOLLOW | _CLOEXEC)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    os.replace(tmp, path)


@contextmanager
def atomic_path(
    path: str | os.PathLike[str], *, suffix: str = "", permissions: int | None = None, fsync: bool = False
) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed over ``path`` when the block ends.

    For tools that need a file name rather than a file object. The temporary file exists
    (empty, created exclusively) when the block starts; on an exception it is removed and
    ``path`` is left as it was.

    Parameters
    ----------
    path : str or Path
        The destination. A symbolic link there is replaced, its target untouched.
    suffix : str
        Appended to the temporary name (e.g. ``".gif"``) for tools that pick the format
        from the file name.
    permissions : int, optional
        Permission bits of the new file (default: as :func:`open` would, or those of the
        regular file replaced).
    fsync : bool
        Flush the file to disk before the rename (for files a resumed run relies on).

    Yields
    ------
    Path
        The temporary path.
    """
    dest = Path(path)
    tmp = _temp_path(dest, suffix)
    os.close(_create(tmp, 0o600 if permissions is not None else 0o666))
    try:
        yield tmp
        _finish(tmp, dest, permissions, fsync)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "w",
    *,
    encoding: str | None = "utf-8",
    newline: str | None = None,
    permissions: int | None = None,
    fsync: bool = False,
) -> Iterator[IO[Any]]:
    """A file object writing to a temporary file; renamed over ``path`` when the block ends.

    Parameters
    ----------
    path : str or Path
        The destination. A symbolic link there is replaced, its target untouched.
    mode : {"w", "wt", "wb"}
        Text or binary.
    encoding, newline
        As for :func:`open` (text mode only; the encoding defaults to UTF-8).
    permissions : int, optional
        Permission bits of the new file (see :func:`atomic_path`).
    fsync : bool
        Flush the file to disk before the rename.

    Yields
    ------
    file object
        Closed when the block ends; on an exception the temporary file is removed and
        ``path`` is left as it was.
    """
    if mode not in ("w", "wt", "wb"):
        raise ValueError(f"atomic_open: mode {mode!r} is not one of 'w', 'wt', 'wb' (a new file is written)")
    binary = mode == "wb"
    dest = Path(path)
    tmp = _temp_path(dest)
    fd = _create(tmp, 0o600 if permissions is not None else 0o666)
    try:
        fh = os.fdopen(fd, mode, encoding=None if binary else encoding, newline=None if binary else newline)
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        _finish(tmp, dest, permissions, fsync=False)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, permissions: int | None = None, fsync: bool = False
) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename; returns the path."""
    with atomic_open(path, "wb", permissions=permissions, fsync=fsync) as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(
    path: str | os.PathLike[str],
    text: str,
    *,
    encoding: str = "utf-8",
    newline: str | None = None,
    permissions: int | None = None,
    fsync: bool = False,
) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename; returns the path."""
    with atomic_open(path, "w", encoding=encoding, newline=newline, permissions=permissions, fsync=fsync) as fh:
        fh.write(text)
    return Path(path)


class LockBusyError(BlockingIOError):
    """The lock is held by another open file (another process, or another open in this one).

    Attributes
    ----------
    holder : str
        What the holder wrote into the lock file (its pid), ``"?"`` when unknown.
    """

    def __init__(self, path: Path, holder: str) -> None:
        super().__init__(errno.EWOULDBLOCK, f"locked by pid {holder}", str(path))
        self.holder = holder


#: Attempts to take a lock whose file other clients create and remove meanwhile.
_LOCK_ATTEMPTS = 100


@contextmanager
def exclusive_lock(path: str | os.PathLike[str]) -> Iterator[int]:
    """Hold an exclusive lock on the lock file ``path`` (POSIX ``flock``) for the block.

    The file is created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` and holds the holder's pid;
    it is removed when the block ends. A lock file left by a client that died is not
    locked (the kernel releases ``flock`` locks with their process) and is taken over. A
    symbolic link at ``path`` is removed and replaced by a lock file: no link is followed,
    the file it pointed to is untouched.

    Yields
    ------
    int
        The lock file's descriptor.

    Raises
    ------
    LockBusyError
        Another open file holds the lock (``holder``: its pid).
    OSError
        ``path`` is a folder or another non-regular file, or cannot be created.
    """
    import fcntl

    lock = Path(path)
    for _ in range(_LOCK_ATTEMPTS):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o644)
        except FileExistsError:
            existing = _open_existing_lock(lock)
            if existing is None:
                continue
            fd = existing
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise LockBusyError(lock, holder) from None
        except BaseException:
            os.close(fd)
            raise
        if _names(lock, fd):
            break
        os.close(fd)  # locked a file its holder removed on release: take the new one
    else:
        raise OSError(errno.EAGAIN, f"could not take the lock in {_LOCK_ATTEMPTS} attempts", str(lock))
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield fd
    finally:
        try:
            if _names(lock, fd):  # removed while locked: the next client creates a new file
                lock.unlink()
        except OSError:  # pragma: no cover - best effort (a read-only folder)
            os.ftruncate(fd, 0)
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)


def _open_existing_lock(lock: Path) -> int | None:
    """Open the existing regular lock file (None: it changed meanwhile, try again)."""
    try:
        info = os.lstat(lock)
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(info.st_mode):
        lock.unlink(missing_ok=True)  # the link itself, never what it points to
        return None
    if not stat.S_ISREG(info.st_mode):
        raise OSError(errno.EISDIR if stat.S_ISDIR(info.st_mode) else errno.EINVAL, "not a regular file", str(lock))
    try:
        return os.open(lock, os.O_RDWR | _NOFOLLOW | _CLOEXEC)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # became a link after the lstat
            return None
        raise


def _names(lock: Path, fd: int) -> bool:
    """Whether ``lock`` is (still) the file open as ``fd``."""
    try:
        info = os.lstat(lock)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (info.st_dev, info.st_ino) == (mine.st_dev, mine.st_ino)
