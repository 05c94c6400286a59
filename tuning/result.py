"""The immutable outcome of a tuning run, and its JSON file."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from tuning.controllers import Gains
from tuning.errors import ConfigError

PACKAGES = ("tuning", "numpy", "scipy", "control", "deap", "joblib", "optuna", "numba")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a result depends on."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


@dataclass(frozen=True)
class Result:
    """What a tuner found, as counted by the `Problem`.

    Attributes
    ----------
    tuner, objective, scenario : str
    gains : Gains
        The recommended gains.
    cost : float
        Their objective value.
    n_evals : int
        Candidates simulated (counted by the Problem, not by the tuner's library).
    wall_time_s : float
    seed : int
    history : dict
        ``K`` (list of [kc, ti, td]), ``cost``, ``batch``, ``penalised``, one entry per evaluation.
    info : dict
        Tuner-specific numbers, e.g. ``ku`` (N/m) and ``pu`` (s) for the rules.
    structure : dict
        ``derivative`` and ``filter_n`` of the tuned PID.
    n_penalised : int
        Candidates that got the finite penalty.
    penalties : dict
        Their count by reason ("unstable loop", "objective returned NaN", ...).
    config_digest : str
        SHA-256 of the config (after overrides).
    interrupted : bool
        True for the best-so-far result of a run stopped by a signal.
    versions : dict
    """

    tuner: str
    objective: str
    scenario: str
    gains: Gains
    cost: float
    n_evals: int
    wall_time_s: float
    seed: int
    history: dict[str, list[Any]] = field(default_factory=dict, repr=False)
    info: dict[str, float] = field(default_factory=dict)
    structure: dict[str, Any] = field(default_factory=dict)
    n_penalised: int = 0
    penalties: dict[str, int] = field(default_factory=dict)
    config_digest: str = ""
    interrupted: bool = False
    versions: dict[str, str] = field(default_factory=package_versions, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict of everything (inf written as None)."""
        d = asdict(self)
        d["gains"] = self.gains.to_dict()
        return _json_safe(d)

    def write(self, directory: Path) -> Path:
        """Write ``result.json`` into ``directory`` atomically; returns its path."""
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / "result.json"
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".result-", suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(self.to_dict(), f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        return path


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer | np.bool_):
        return x.item()
    return x


def load_gains(path: str | Path) -> tuple[str, Gains, dict[str, Any]]:
    """Tuner name, gains and PID structure of a ``result.json`` (or a directory holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "result.json"
    try:
        d = json.loads(p.read_text())
        g = d["gains"]
        gains = Gains(float(g["kc"]), g.get("ti"), g.get("td"))
        return str(d.get("tuner", "tuned")), gains, dict(d.get("structure") or {})
    except FileNotFoundError as exc:
        raise ConfigError(
            f"result file {str(p)!r} not found (written by tuning tune --out DIR)"
        ) from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"result file {str(p)!r} is not a tuning result: {exc}") from exc
