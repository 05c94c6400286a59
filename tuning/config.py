"""TOML configs: load, override with ``--set KEY=VALUE``, validate, build the model objects.

Every invalid value raises `ConfigError` with one line naming the key, what is wrong and
what would be right; an unknown key comes with the nearest valid name.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.loop import Loop
from tuning.plant import LinearPlant, QuarterCar, plant_from_ss, plant_from_tf
from tuning.scenario import Scenario
from tuning.signals import PiecewiseConstant, constant, random_bumps, table
from tuning.simulate import Response, simulate

TOP_KEYS = (
    "title",
    "plant",
    "actuator",
    "sensor",
    "simulation",
    "controllers",
    "scenarios",
    "plots",
    "tuning",
    "tuners",
    "bounds",
)
TUNING_KEYS = ("tuner", "objective", "scenario", "budget", "seed", "jobs", "derivative", "filter_n")
BOUNDS_KEYS = ("kc", "ti", "td", "log_kc")
PLANT_KEYS = {
    "quarter-car": ("kind", "ms", "mus", "cs", "ks", "kus"),
    "tf": ("kind", "num", "den"),
    "ss": ("kind", "A", "B", "C", "D", "E"),
}
PID_KEYS = ("kind", "kc", "ti", "td", "derivative", "filter_n", "description")
IMC_KEYS = ("kind", "lambda", "order", "model", "description")
SCENARIO_KEYS = ("horizon", "dt", "setpoint", "road", "force", "description")
SIGNAL_TABLE_KEYS = ("times", "values")
SIGNAL_RANDOM_KEYS = ("kind", "seed", "amplitude", "duration", "start", "stop")


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller of the config: a PID structure with its gains, or an IMC."""

    name: str
    controller: PID | IMC
    gains: Gains | None = None
    description: str = ""

    def simulate(self, loop: Loop, scenario: Scenario, trajectories: bool = False) -> Response:
        """This controller's response to ``scenario`` (S = 1)."""
        K = None if self.gains is None else self.gains.as_row()[None]
        return simulate(loop, scenario, self.controller, K, trajectories=trajectories)


@dataclass(frozen=True)
class TuningSpec:
    """The ``[tuning]``, ``[tuners.NAME]`` and ``[bounds]`` tables: defaults of ``tuning tune``.

    Attributes
    ----------
    tuner : str
    objective : str or dict
        A name, ``"module:function"``, or a table with parameters.
    scenario : str
    budget, seed : int
    jobs : int or None
        Worker processes; None for all cores.
    structure : PID
        Derivative options of the tuned PID.
    options : dict of str to dict
        Options per tuner name.
    bounds : dict
        Overrides of the default bounds: ``kc``, ``ti``, ``td`` as [low, high], ``log_kc``.
    """

    tuner: str = "ga"
    objective: str | dict[str, Any] = "ise"
    scenario: str = "1"
    budget: int = 2000
    seed: int = 0
    jobs: int | None = None
    structure: PID = field(default_factory=PID)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    bounds: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Config:
    """A validated config and the objects built from it."""

    data: dict[str, Any]
    loop: Loop
    controllers: dict[str, ControllerSpec]
    scenarios: dict[str, Scenario]
    plot_groups: list[list[str]] = field(default_factory=list)
    source: str = "<memory>"
    tuning: TuningSpec = field(default_factory=TuningSpec)

    @property
    def digest(self) -> str:
        """SHA-256 of the config's data (after overrides), to tie results to their config."""
        blob = json.dumps(self.data, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()

    def scenario(self, name: str) -> Scenario:
        """The scenario ``name``; a ConfigError naming the valid ones if there is none."""
        if name not in self.scenarios:
            raise ConfigError(f"unknown scenario {name!r}{_hint(name, self.scenarios)}")
        return self.scenarios[name]

    def controller(self, name: str) -> ControllerSpec:
        """The controller ``name``; a ConfigError naming the valid ones if there is none."""
        if name not in self.controllers:
            raise ConfigError(f"unknown controller {name!r}{_hint(name, self.controllers)}")
        return self.controllers[name]


def _hint(name: str, valid: Any) -> str:
    names = [str(v) for v in valid]
    near = difflib.get_close_matches(str(name), names, n=1, cutoff=0.5)
    listing = ", ".join(names) if len(names) <= 12 else ", ".join(names[:12]) + ", ..."
    if near:
        return f"; did you mean {near[0]!r}? (valid: {listing})"
    return f"; valid: {listing}" if names else ""


def _check_keys(table_: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in table_:
        if key not in allowed:
            full = f"{where}.{key}" if where else key
            raise ConfigError(f"unknown key {full!r}{_hint(key, allowed)}")


def _table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table (e.g. [{where}]), got {type(value).__name__}")
    return value


def _number(
    tbl: dict[str, Any],
    key: str,
    where: str,
    default: float | None = None,
    *,
    positive: bool = False,
    nonneg: bool = False,
) -> float | None:
    if key not in tbl:
        return default
    value = tbl[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}.{key} must be a number (got {value!r})")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{where}.{key} must be a finite number (got {value})")
    if positive and value <= 0:
        raise ConfigError(f"{where}.{key} must be > 0 (got {value:g})")
    if nonneg and value < 0:
        raise ConfigError(f"{where}.{key} must be >= 0 (got {value:g})")
    return value


def _string(
    tbl: dict[str, Any], key: str, where: str, choices: tuple[str, ...], default: str
) -> str:
    value = tbl.get(key, default)
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(
            f"{where}.{key} must be one of {', '.join(repr(c) for c in choices)} (got {value!r})"
        )
    return value


def _numbers(value: Any, where: str) -> list[float]:
    if not isinstance(value, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        raise ConfigError(f"{where} must be a list of numbers (got {value!r})")
    return [float(v) for v in value]


def _plant(data: dict[str, Any]) -> LinearPlant:
    tbl = _table(data.get("plant", {}), "plant")
    kind = _string(tbl, "kind", "plant", tuple(PLANT_KEYS), "quarter-car")
    _check_keys(tbl, PLANT_KEYS[kind], "plant")
    if kind == "quarter-car":
        defaults = QuarterCar()
        values = {
            k: _number(tbl, k, "plant", getattr(defaults, k))
            for k in ("ms", "mus", "cs", "ks", "kus")
        }
        return QuarterCar(**values).linear_plant()
    if kind == "tf":
        for key in ("num", "den"):
            if key not in tbl:
                raise ConfigError(f"plant.{key} is required for kind = 'tf' (e.g. {key} = [1.0])")
        return plant_from_tf(_numbers(tbl["num"], "plant.num"), _numbers(tbl["den"], "plant.den"))
    for key in ("A", "B", "C"):
        if key not in tbl:
            raise ConfigError(f"plant.{key} is required for kind = 'ss'")
    A = tbl["A"]
    if not isinstance(A, list) or not all(isinstance(row, list) for row in A):
        raise ConfigError("plant.A must be a list of rows, e.g. A = [[0, 1], [-2, -3]]")
    rows = [_numbers(row, f"plant.A[{i}]") for i, row in enumerate(A)]
    E = _numbers(tbl["E"], "plant.E") if "E" in tbl else None
    D = _number(tbl, "D", "plant", 0.0)
    return plant_from_ss(rows, _numbers(tbl["B"], "plant.B"), _numbers(tbl["C"], "plant.C"), D, E)


def _signal(value: Any, where: str, horizon: float) -> PiecewiseConstant:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return constant(_number({"v": value}, "v", where))
    if isinstance(value, dict):
        if value.get("kind") == "random":
            _check_keys(value, SIGNAL_RANDOM_KEYS, where)
            seed = value.get("seed", 0)
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise ConfigError(f"{where}.seed must be an integer >= 0 (got {seed!r})")
            amp = _numbers(value.get("amplitude", [-0.05, 0.05]), f"{where}.amplitude")
            dur = _numbers(value.get("duration", [1.0, 10.0]), f"{where}.duration")
            if len(amp) != 2 or len(dur) != 2:
                raise ConfigError(f"{where}.amplitude and .duration must be [low, high] pairs")
            start = _number(value, "start", where, 0.0, nonneg=True)
            # the road beyond the horizon is never seen: do not draw it
            stop = min(_number(value, "stop", where, horizon, positive=True), horizon)
            return random_bumps(seed, (amp[0], amp[1]), (dur[0], dur[1]), start, stop, where)
        if "kind" in value:
            raise ConfigError(f"{where}.kind must be 'random' (got {value['kind']!r})")
        _check_keys(value, SIGNAL_TABLE_KEYS, where)
        if "times" not in value or "values" not in value:
            raise ConfigError(f"{where} needs times = [...] and values = [...]")
        return table(
            _numbers(value["times"], f"{where}.times"),
            _numbers(value["values"], f"{where}.values"),
            where,
        )
    raise ConfigError(
        f"{where} must be a number, a table {{times = [...], values = [...]}} or "
        f"{{kind = 'random', ...}} (got {value!r})"
    )


def _scenarios(data: dict[str, Any]) -> dict[str, Scenario]:
    sim = _table(data.get("simulation", {}), "simulation")
    _check_keys(sim, ("dt", "horizon"), "simulation")
    dt0 = _number(sim, "dt", "simulation", 0.01, positive=True)
    horizon0 = _number(sim, "horizon", "simulation", 300.0, positive=True)
    out = {}
    for name, tbl in _table(data.get("scenarios", {}), "scenarios").items():
        where = f"scenarios.{name}"
        tbl = _table(tbl, where)
        _check_keys(tbl, SCENARIO_KEYS, where)
        horizon = _number(tbl, "horizon", where, horizon0, positive=True)
        dt = _number(tbl, "dt", where, dt0, positive=True)
        if "setpoint" in tbl and "force" in tbl:
            raise ConfigError(
                f"{where}: give setpoint (closed loop) or force (open loop), not both"
            )
        if "setpoint" not in tbl and "force" not in tbl:
            raise ConfigError(
                f"{where} needs setpoint = ... (closed loop) or force = ... (open loop)"
            )
        kwargs: dict[str, Any] = {}
        if "setpoint" in tbl:
            kwargs["setpoint"] = _signal(tbl["setpoint"], f"{where}.setpoint", horizon)
        if "force" in tbl:
            kwargs["force"] = _signal(tbl["force"], f"{where}.force", horizon)
        if "road" in tbl:
            kwargs["road"] = _signal(tbl["road"], f"{where}.road", horizon)
        desc = tbl.get("description", "")
        out[str(name)] = Scenario(str(name), horizon, dt, description=str(desc), **kwargs)
    return out


def _controllers(data: dict[str, Any]) -> dict[str, ControllerSpec]:
    out = {}
    for name, tbl in _table(data.get("controllers", {}), "controllers").items():
        where = f"controllers.{name}"
        tbl = _table(tbl, where)
        kind = _string(tbl, "kind", where, ("pid", "imc"), "pid")
        desc = str(tbl.get("description", ""))
        if kind == "imc":
            _check_keys(tbl, IMC_KEYS, where)
            order = tbl.get("order")
            if order is not None and (isinstance(order, bool) or not isinstance(order, int)):
                raise ConfigError(f"{where}.order must be an integer >= 1 (got {order!r})")
            model = _string(tbl, "model", where, ("loop", "plant"), "loop")
            lam = _number(tbl, "lambda", where, 5.0, positive=True)
            out[str(name)] = ControllerSpec(str(name), IMC(lam, order, model), None, desc)
            continue
        _check_keys(tbl, PID_KEYS, where)
        if "kc" not in tbl:
            raise ConfigError(f"{where}.kc is required (the proportional gain, N/m)")
        kc = _number(tbl, "kc", where)
        ti = _number(tbl, "ti", where, None, positive=True)
        td = _number(tbl, "td", where, None, nonneg=True)
        deriv = _string(tbl, "derivative", where, ("error", "measurement"), "error")
        n = _number(tbl, "filter_n", where, None, positive=True)
        out[str(name)] = ControllerSpec(str(name), PID(deriv, n), Gains(kc, ti, td), desc)
    return out


def _integer(
    tbl: dict[str, Any], key: str, where: str, default: int | None, low: int
) -> int | None:
    if key not in tbl:
        return default
    v = tbl[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ConfigError(f"{where}.{key} must be an integer >= {low} (got {v!r})")
    return v


def _tuning(data: dict[str, Any]) -> TuningSpec:
    tbl = _table(data.get("tuning", {}), "tuning")
    _check_keys(tbl, TUNING_KEYS, "tuning")
    tuner = tbl.get("tuner", "ga")
    if not isinstance(tuner, str):
        raise ConfigError(f"tuning.tuner must be a name (got {tuner!r})")
    objective = tbl.get("objective", "ise")
    if not isinstance(objective, str | dict):
        raise ConfigError(f"tuning.objective must be a name or a table (got {objective!r})")
    scenario = str(tbl.get("scenario", "1"))
    deriv = _string(tbl, "derivative", "tuning", ("error", "measurement"), "error")
    n = _number(tbl, "filter_n", "tuning", None, positive=True)
    options = _table(data.get("tuners", {}), "tuners")
    for name, opts in options.items():
        _table(opts, f"tuners.{name}")
    bounds = _table(data.get("bounds", {}), "bounds")
    _check_keys(bounds, BOUNDS_KEYS, "bounds")
    for key in ("kc", "ti", "td"):
        if key in bounds:
            pair = _numbers(bounds[key], f"bounds.{key}")
            if len(pair) != 2:
                raise ConfigError(f"bounds.{key} must be [low, high] (got {bounds[key]!r})")
    if "log_kc" in bounds and not isinstance(bounds["log_kc"], bool):
        raise ConfigError(f"bounds.log_kc must be true or false (got {bounds['log_kc']!r})")
    return TuningSpec(
        tuner=tuner,
        objective=objective,
        scenario=scenario,
        budget=_integer(tbl, "budget", "tuning", 2000, 1),
        seed=_integer(tbl, "seed", "tuning", 0, 0),
        jobs=_integer(tbl, "jobs", "tuning", None, 1),
        structure=PID(deriv, n),
        options={str(k): dict(v) for k, v in options.items()},
        bounds=dict(bounds),
    )


def build(data: dict[str, Any], source: str = "<memory>") -> Config:
    """Validate a config's data and build its objects.

    Parameters
    ----------
    data : dict
        The parsed TOML document (after overrides).
    source : str
        Where it came from, for messages.
    """
    data = _table(data, "config")
    _check_keys(data, TOP_KEYS, "")
    plant = _plant(data)
    act = _table(data.get("actuator", {}), "actuator")
    sen = _table(data.get("sensor", {}), "sensor")
    _check_keys(act, ("tau",), "actuator")
    _check_keys(sen, ("tau",), "sensor")
    loop = Loop(
        plant,
        _number(act, "tau", "actuator", 10.0, positive=True),
        _number(sen, "tau", "sensor", 30.0, positive=True),
    )
    controllers = _controllers(data)
    scenarios = _scenarios(data)
    plots = _table(data.get("plots", {}), "plots")
    _check_keys(plots, ("groups",), "plots")
    groups = plots.get("groups", [])
    if not isinstance(groups, list) or not all(
        isinstance(g, list) and all(isinstance(n, str) for n in g) for g in groups
    ):
        raise ConfigError('plots.groups must be a list of lists of controller names, e.g. [["P"]]')
    for g in groups:
        for n in g:
            if n not in controllers:
                raise ConfigError(
                    f"plots.groups names unknown controller {n!r}{_hint(n, controllers)}"
                )
    return Config(data, loop, controllers, scenarios, groups, source, _tuning(data))


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``KEY=VALUE`` into the dotted key path and a TOML-parsed value.

    A value that is not valid TOML (``--set plant.kind=tf``) is taken as a string.
    Controller and scenario names may be quoted: ``controllers."PI(ZN)".kc=1e5``.
    """
    if "=" not in text:
        raise ConfigError(f"--set needs KEY=VALUE, e.g. --set plant.ms=2500 (got {text!r})")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        parsed = tomllib.loads(f"{key} = {raw.strip()}")
    except tomllib.TOMLDecodeError:
        try:
            parsed = tomllib.loads(f"{key} = {json.dumps(raw.strip())}")
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--set {text!r}: the key is not a valid dotted TOML key") from exc
    path: list[str] = []
    node: Any = tomllib.loads(f"{key} = 0")  # the key alone tells how deep the path goes
    while isinstance(node, dict):
        ((k, node),) = node.items()
        path.append(k)
    value: Any = parsed
    for k in path:
        value = value[k]
    return path, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A copy of ``data`` with ``--set`` overrides applied (validated later by `build`)."""
    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for i, key in enumerate(path[:-1]):
            nxt = node.setdefault(key, {})
            if not isinstance(nxt, dict):
                where = ".".join(path[: i + 1])
                raise ConfigError(f"--set {text!r}: {where} is a value, not a table")
            node = nxt
        node[path[-1]] = value
    return data


def load(path: str | Path, overrides: list[str] | None = None) -> Config:
    """Read a TOML config, apply ``--set`` overrides, validate and build it."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {str(p)!r} not found (try configs/paper.toml)") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {str(p)!r} cannot be read: {exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    return build(apply_overrides(data, overrides or []), str(p))
