"""The files a run reads and writes, and how: atomically, never through a link, bounded.

Everything `tuning` writes into a run or comparison directory goes through `write_atomic`
(a temporary file renamed over the target: a reader sees the old file or the new one) or
`append_line` (fsynced, ``O_NOFOLLOW``); everything it reads from disk through `read_text`,
which takes regular files of a bounded size only (a FIFO, ``/dev/zero`` or a 30 GB file is a
one-line error, not a hang). `locked` gives a run its directory.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import stat
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from tuning.errors import ConfigError

#: largest config or run file read, bytes (a run of a million evaluations writes ~150 MB)
MAX_READ = 1 << 30


def read_text(path: Path, what: str, limit: int = MAX_READ) -> str:
    """The text of a regular file of at most ``limit`` bytes; a one-line ConfigError else.

    Raises FileNotFoundError (for the caller to word) when there is no such file.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise ConfigError(f"{what} {str(path)!r} cannot be read: {exc.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(f"{what} {str(path)!r} is not a regular file")
        if info.st_size > limit:
            raise ConfigError(
                f"{what} {str(path)!r} is {info.st_size:,} bytes, more than the {limit:,} a "
                f"{what} may have"
            )
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    finally:
        os.close(fd)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {str(path)!r} is not UTF-8 text: {exc.reason}") from None


def read_json_lines(path: Path, what: str) -> tuple[list[tuple[int, Any]], bool]:
    """The records of a JSON-lines log with their line numbers (from 1), and whether it is torn.

    Torn: the file ends without a newline (a write cut short). A last line that is not JSON is
    the one a crash tore mid-write: dropped. Any other line that is not JSON is a one-line
    ConfigError. A missing file holds no records.
    """
    path = Path(path)
    text = read_text(path, what) if path.exists() else ""
    lines = text.split("\n")
    records = []
    for i, line in enumerate(lines):
        if not line:
            continue
        try:
            records.append((i + 1, json.loads(line)))
        except ValueError:
            if i == len(lines) - 1:
                break
            raise ConfigError(f"--resume: {path} line {i + 1} is not JSON (corrupt)") from None
    return records, bool(text) and not text.endswith("\n")


def _own_file(fd: int, path: Path) -> None:
    """Refuse a file that is not a regular file of its own (a FIFO, a directory, a hard link).

    A hard link would make the run write into a file that also lives elsewhere (a directory
    copied with ``cp -al``, say), and two such directories would share one lock.
    """
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{str(path)!r} is not a regular file; remove it")
    if info.st_nlink > 1:
        raise ConfigError(
            f"{str(path)!r} has {info.st_nlink} hard links: a run writes only files of its own "
            "(copy the directory without hard links, e.g. cp -r)"
        )


def ensure_dir(path: Path) -> Path:
    """Make ``path`` a directory (with its parents); a one-line ConfigError if it cannot be.

    A file or a device in its place, or a directory that may not be created, is bad input
    (``--out /dev/null``), not a crash.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{str(path)!r} is a file, not a directory; give a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create directory {str(path)!r}: {exc.strerror}") from None
    return path


def _umask() -> int:
    """The process's file-creation mask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader sees the old or the new file, never half.

    The file gets the permissions of any file the user creates (0666 less the umask), not
    the 0600 of the temporary file it is renamed from.
    """
    ensure_dir(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=".tmp")
    except OSError as exc:
        raise ConfigError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def append_line(path: Path, line: str) -> None:
    """Append one line to ``path`` and fsync it; never through a symbolic link.

    A run directory is the run's own: a link planted in it must not make the run write
    elsewhere (``O_NOFOLLOW`` refuses to open a link; the error is one line).
    """
    try:
        fd = os.open(
            path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666
        )
    except OSError as exc:
        raise ConfigError(
            f"cannot append to {str(path)!r}: {exc.strerror} (a run's files must be regular "
            "files in its directory, not links)"
        ) from None
    try:
        _own_file(fd, path)
    except ConfigError:
        os.close(fd)
        raise
    with os.fdopen(fd, "a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


LOCK = "run.lock"


@contextlib.contextmanager
def locked(directory: Path, what: str = "tuning tune") -> Iterator[None]:
    """Hold ``directory`` for this process: a second run on it is refused in one line.

    An advisory lock (``flock``) on ``DIR/run.lock``, which names its holder; the system drops
    it when the holder ends, however it ends (``kill -9`` included), so it is never stale.
    """
    ensure_dir(directory)
    path = directory / LOCK
    if path.is_symlink():
        raise ConfigError(f"{path} is a symbolic link; a run directory holds regular files only")
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    except OSError as exc:
        raise ConfigError(f"cannot lock {str(path)!r}: {exc.strerror}") from None
    try:
        _own_file(fd, path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
            except ValueError:
                holder = {}
            who = (
                f"pid {holder.get('pid')} on {holder.get('host')} ({holder.get('command')}, "
                f"since {holder.get('since')})"
                if holder
                else "another process"
            )
            raise ConfigError(
                f"{str(directory)!r} is in use by {who}; wait for it to finish or give "
                "another directory"
            ) from None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": what,
            "since": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
        except OSError as exc:
            raise ConfigError(f"cannot write {str(path)!r}: {exc.strerror}") from None
        yield
    finally:
        os.close(fd)  # releases the lock
