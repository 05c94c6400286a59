"""Checkpoints of a tuning run: ``DIR/run.json`` (what the run is) and ``DIR/history.jsonl``.

``run.json`` is written once, atomically (a temporary file renamed over it). Every evaluated
batch is appended to ``history.jsonl`` as one line, flushed and fsynced before the tuner sees
its costs, so a crash or a ``kill -9`` loses at most the batch in flight; a torn last line is
ignored on reading. A resumed run replays the tuner from its seed, answering its first
batches from the history instead of simulating them: for a deterministic tuner the resumed
run then ends exactly where an uninterrupted one would.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from tuning.errors import ConfigError
from tuning.files import append_line, ensure_dir, read_text, write_atomic

FORMAT = 1


def _no_links(directory: Path) -> None:
    """Refuse a run directory whose files are symbolic links (they could point anywhere)."""
    for name in ("run.json", "history.jsonl", "result.json"):
        if (directory / name).is_symlink():
            raise ConfigError(
                f"--resume {str(directory)!r}: {name} is a symbolic link; a run directory "
                "holds regular files only"
            )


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
            meta = json.loads(read_text(directory / "run.json", "run file"))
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
        text = read_text(path, "history file") if path.exists() else ""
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
