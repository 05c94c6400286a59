"""Checkpoints of a tuning run: ``DIR/run.json`` (what the run is) and ``DIR/history.jsonl``.

``run.json`` is written once, atomically (a temporary file renamed over it). Every evaluated
batch is appended to ``history.jsonl`` as one line, flushed and fsynced before the tuner sees
its costs, so a crash or a ``kill -9`` loses at most the batch in flight; a torn last line is
ignored on reading. A resumed run replays the tuner from its seed, answering its first
batches from the history instead of simulating them: for a deterministic tuner the resumed
run then ends exactly where an uninterrupted one would.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tuning.errors import ConfigError

FORMAT = 1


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
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        raise ConfigError(
            f"cannot append to {str(path)!r}: {exc.strerror} (a run's files must be regular "
            "files in its directory, not links)"
        ) from None
    with os.fdopen(fd, "a", encoding="utf-8") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def _no_links(directory: Path) -> None:
    """Refuse a run directory whose files are symbolic links (they could point anywhere)."""
    for name in ("run.json", "history.jsonl", "result.json"):
        if (directory / name).is_symlink():
            raise ConfigError(
                f"--resume {str(directory)!r}: {name} is a symbolic link; a run directory "
                "holds regular files only"
            )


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
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    try:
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
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


class Checkpoint:
    """The checkpoint directory of one tuning run.

    Parameters
    ----------
    directory : Path
    meta : dict
        What is needed to rebuild the run: config data, tuner, options, objective, scenario,
        budget, seed, jobs.
    """

    def __init__(self, directory: Path, meta: dict[str, Any]) -> None:
        self.directory = directory
        self.meta = meta
        self.history = directory / "history.jsonl"

    @classmethod
    def start(cls, directory: Path, meta: dict[str, Any]) -> Checkpoint:
        """Begin a new run in ``directory`` (replacing a previous run's checkpoint there)."""
        ensure_dir(directory)
        write_atomic(directory / "run.json", json.dumps({"format": FORMAT, **meta}, indent=1))
        write_atomic(directory / "history.jsonl", "")
        return cls(directory, meta)

    @classmethod
    def open(
        cls, directory: Path, *, repair: bool = True
    ) -> tuple[Checkpoint, list[dict[str, Any]]]:
        """An existing checkpoint and its recorded batches, for ``--resume``.

        With ``repair``, a torn last line (a crash mid-write) is also dropped from the file.
        """
        _no_links(directory)
        try:
            meta = json.loads((directory / "run.json").read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(
                f"--resume {str(directory)!r}: no run.json there (a run writes it with --out DIR)"
            ) from None
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"--resume {str(directory)!r}: run.json is unreadable: {exc}"
            ) from exc
        if meta.pop("format", None) != FORMAT:
            raise ConfigError(f"--resume {str(directory)!r}: run.json is of another format")
        batches = []
        path = directory / "history.jsonl"
        text = path.read_text(encoding="utf-8") if path.exists() else ""
        lines = text.split("\n")
        for i, line in enumerate(lines):
            if not line:
                continue
            try:
                batches.append(json.loads(line))
            except ValueError:
                if i == len(lines) - 1:  # torn by a crash mid-write: the batch in flight
                    break
                raise ConfigError(f"--resume: {path} line {i + 1} is corrupt") from None
        if repair and text and not text.endswith("\n"):
            # keep the file consistent with what we replay: drop the torn tail
            write_atomic(path, "".join(json.dumps(b) + "\n" for b in batches))
        return cls(directory, meta), batches

    def append(self, problem) -> None:
        """Listener of a `Problem`: append its last batch (skipped while replaying)."""
        if problem.replaying:
            return
        h = problem.history
        rec = {
            "K": h.K[-1].tolist(),
            "cost": h.cost[-1].tolist(),
            "penalised": h.penalised[-1].tolist(),
            "reason": h.reason[-1],
            "time": float(h.time[-1][0]) if len(h.time[-1]) else 0.0,
        }
        append_line(self.history, json.dumps(rec) + "\n")


def replay_batches(
    batches: list[dict[str, Any]],
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]]:
    """Recorded batches as arrays ``(K, cost, penalised, reason)`` for `Problem.replay`."""
    out = []
    for b in batches:
        K = np.array(b["K"], dtype=float).reshape(-1, 3)
        out.append(
            (
                K,
                np.array(b["cost"], dtype=float),
                np.array(b["penalised"], dtype=bool),
                list(b["reason"]),
            )
        )
    return out
