"""Files written atomically (a finished file is either complete or absent, with the mode
the umask gives), and output folders that one process at a time may write."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from ac2mpc.errors import ParameterError

LOCK_NAME = ".ac2mpc.lock"
PARTIAL_SUFFIX = ".ac2mpc-partial"
"""The end of a temporary file's name while it is written (``.NAME.XXXXXXXX`` + this): one
left by a killed process is removed when the folder is next claimed."""


def _umask() -> int:
    try:  # Linux says it without changing it (setting it to read it races with threads)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _file_mode() -> int:
    """The mode a newly written file gets: 0666 less the umask (what ``open`` would give)."""
    return 0o666 & ~_umask()


def write_atomic(path: str | Path, write: Callable[[IO[Any]], None], binary: bool = False) -> Path:
    """Write through ``write(file)`` into a temporary file beside ``path``, then rename."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=PARTIAL_SUFFIX, dir=p.parent)
    try:
        os.fchmod(fd, _file_mode())  # mkstemp makes 0600; a written file follows the umask
        with os.fdopen(fd, "wb" if binary else "w", newline=None if binary else "") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def digest(data: bytes) -> str:
    """The short content hash the run keys use: the first 16 hex digits of sha256."""
    return hashlib.sha256(data).hexdigest()[:16]


def content_key(spec: str) -> str:
    """What a run depends on when given ``spec``, a name or a file: for an existing file
    ``sha256:`` and the start of its bytes' hash (a copy, or another spelling of its path, is
    the same; an edited file is not), else ``spec`` itself."""
    p = Path(spec)
    if p.is_file():
        return "sha256:" + digest(p.read_bytes())
    return spec


def write_json(path: str | Path, obj: Any) -> Path:
    return write_atomic(path, lambda fh: json.dump(obj, fh, indent=2, sort_keys=False))


_held: dict[str, int] = {}  # folder -> open lock file descriptor, for this process's life


def claim_output(folder: str | Path, what: str = "--out") -> Path:
    """Make sure ``folder`` can take this run's outputs before any long work starts, and
    hold it for this process: it must not be a file, must be creatable and writable, and no
    other process may hold it. The hold is an advisory lock (``flock``) on a file inside;
    the system releases it when the holder ends, so a lock left by a killed process is
    simply taken over. Raises ParameterError naming the problem (and the other process)."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise ParameterError(f"{what} = {str(p)!r} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{what} = {str(p)!r} cannot be created: {exc.strerror}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ParameterError(f"{what} = {str(p)!r} is not writable")
    key = str(p.resolve())
    if key in _held:
        return p
    lock = p / LOCK_NAME
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, _file_mode())
    except OSError as exc:
        raise ParameterError(f"{what} = {str(p)!r}: cannot create {LOCK_NAME}: "
                             f"{exc.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise ParameterError(f"{what} = {str(p)!r} is in use by {other}; wait for it, or "
                             "use another folder") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"process {os.getpid()}\n".encode(), 0)
    _held[key] = fd
    _remove_partial_files(p)
    return p


def _held_by_another(folder: Path) -> bool:
    """Whether another process holds ``folder`` (its lock file is locked, and not by this
    process: a second descriptor of this process would be refused by its own lock)."""
    if str(folder.resolve()) in _held:
        return False
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # also drops the shared lock taken to test it


def _remove_partial_files(root: Path) -> None:
    """Remove what killed writers left half-written under ``root``, which this process has
    just claimed: nobody else writes in it, except in a subfolder another process holds
    (a training of its own, say), which is left alone."""
    for here, dirs, files in os.walk(root):
        d = Path(here)
        dirs[:] = [x for x in dirs if not _held_by_another(d / x)]
        for name in files:
            if name.startswith(".") and name.endswith(PARTIAL_SUFFIX):
                (d / name).unlink(missing_ok=True)


def close_inherited_holds() -> None:
    """In a process forked from a holder (a pool worker): close its copies of the holds'
    lock files. A lock belongs to the open file, which a fork shares, so a worker left
    running by a killed holder kept its folders locked."""
    for fd in _held.values():
        try:
            os.close(fd)
        except OSError:
            pass
    _held.clear()


def release_output(folder: str | Path) -> None:
    """Give up this process's hold on ``folder`` (no-op if it holds none)."""
    fd = _held.pop(str(Path(folder).resolve()), None)
    if fd is not None:
        os.close(fd)
