"""TOML configs: load, override with ``--set KEY=VALUE``, build the model objects.

What a config may hold is data in `tuning.schema`, which validates it (one-line `ConfigError`s
naming the key, what is wrong and what would be right; an unknown key comes with the nearest
valid name); this module applies the rules between tables and builds the objects.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tuning import schema
from tuning.controllers import IMC, PID, Gains
from tuning.errors import ConfigError
from tuning.files import read_text
from tuning.loop import Loop
from tuning.plant import LinearPlant, QuarterCar, plant_from_ss, plant_from_tf
from tuning.scenario import Scenario
from tuning.signals import PiecewiseConstant, constant, random_bumps, table
from tuning.simulation import Response, simulate
from tuning.units import Units

_TUNING = schema.TUNING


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
    scenario : str or None
        The scenario to tune on; None when the config does not say (see
        `Config.default_scenario`).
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

    tuner: str = _TUNING.key("tuner").default
    objective: str | dict[str, Any] = _TUNING.key("objective").default
    scenario: str | None = _TUNING.key("scenario").default
    budget: int = _TUNING.key("budget").default
    seed: int = _TUNING.key("seed").default
    jobs: int | None = _TUNING.key("jobs").default
    structure: PID = field(default_factory=PID)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    bounds: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Config:
    """A validated config and the objects built from it.

    Attributes
    ----------
    data : dict
        The document as given (after overrides), without defaults filled in; `digest` hashes it.
    loop : Loop
    controllers, scenarios : dict
        By name, in file order.
    plot_groups : list of list of str
        Controller names, one figure per group.
    source : str
        Where the config came from, for messages.
    tuning : TuningSpec
    units : Units
        Units of y and u: ``[units]``, else by plant kind (quarter-car: m and N).
    """

    data: dict[str, Any]
    loop: Loop
    controllers: dict[str, ControllerSpec]
    scenarios: dict[str, Scenario]
    plot_groups: list[list[str]] = field(default_factory=list)
    source: str = "<memory>"
    tuning: TuningSpec = field(default_factory=TuningSpec)
    units: Units = field(default_factory=Units)

    @property
    def digest(self) -> str:
        """SHA-256 of the config's data (after overrides), to tie results to their config."""
        blob = json.dumps(self.data, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()

    def scenario(self, name: str) -> Scenario:
        """The scenario ``name``; a ConfigError naming the valid ones if there is none."""
        if name not in self.scenarios:
            raise ConfigError(f"unknown scenario {name!r}{schema.hint(name, self.scenarios)}")
        return self.scenarios[name]

    def controller(self, name: str) -> ControllerSpec:
        """The controller ``name``; a ConfigError naming the valid ones if there is none."""
        if name not in self.controllers:
            raise ConfigError(f"unknown controller {name!r}{schema.hint(name, self.controllers)}")
        return self.controllers[name]

    def default_scenario(self, closed_loop: bool = False) -> str:
        """The scenario to run when none is asked for.

        ``[tuning] scenario`` if the config gives one, else the first scenario in file order;
        with ``closed_loop`` the first closed-loop one (one with a set-point).

        Raises
        ------
        ConfigError
            If there is no such scenario, naming what to add; if ``[tuning] scenario`` names
            an unknown scenario, or (with ``closed_loop``) an open-loop one.
        """
        closed = [n for n, s in self.scenarios.items() if not s.open_loop]
        name = self.tuning.scenario
        if name is not None:
            if name not in self.scenarios:
                raise ConfigError(
                    f"tuning.scenario names unknown scenario {name!r}"
                    f"{schema.hint(name, self.scenarios)}"
                )
            if closed_loop and self.scenarios[name].open_loop:
                listing = ", ".join(repr(n) for n in closed) or "none defined"
                raise ConfigError(
                    f"tuning.scenario = {name!r} is an open-loop scenario (it gives a force); "
                    f"name a closed-loop one (with a setpoint): {listing}"
                )
            return name
        names = closed if closed_loop else list(self.scenarios)
        if not names:
            what = "closed-loop scenario" if closed_loop else "scenario"
            raise ConfigError(
                f"{self.source} defines no {what}; add e.g. [scenarios.step] setpoint = 1.0"
            )
        return names[0]


def build(data: dict[str, Any], source: str = "<memory>") -> Config:
    """Validate a config's data against `tuning.schema` and build its objects.

    Parameters
    ----------
    data : dict
        The parsed TOML document (after overrides); kept as given in `Config.data`.
    source : str
        Where it came from, for messages.
    """
    v = schema.check(data)
    act, sen = v["actuator"], v["sensor"]
    loop = Loop(
        _plant(v["plant"]),
        act["tau"] if act["kind"] == "lag" else None,
        sen["tau"] if sen["kind"] == "lag" else None,
    )
    controllers = _controllers(v["controllers"])
    scenarios = _scenarios(v["scenarios"], v["simulation"])
    groups = v["plots"]["groups"]
    for g in groups:
        for n in g:
            if n not in controllers:
                raise ConfigError(
                    f"plots.groups names unknown controller {n!r}{schema.hint(n, controllers)}"
                )
    _check_resolvable(loop, scenarios)
    return Config(data, loop, controllers, scenarios, groups, source, _tuning(v, data), _units(v))


#: fastest mode a step may hold: |λ|·dt above this and the zero-order hold of the loop
#: (its matrix exponential, by scaling and squaring) loses digits; 1e-12 s at dt = 0.01 s
#: already moved ISE in the fourth digit, and 1e-20 s made the loop look unstable
MAX_STIFFNESS = 1e6


def _check_resolvable(loop: Loop, scenarios: dict[str, Any]) -> None:
    """Refuse a lag or plant mode far faster than a scenario's step can resolve."""
    import numpy as np

    if not scenarios:
        return
    dt = min(sc.dt for sc in scenarios.values())
    parts = [("actuator.tau", loop.tau_v), ("sensor.tau", loop.tau_m)]
    for key, tau in parts:
        if tau is not None and dt / tau > MAX_STIFFNESS:
            raise ConfigError(
                f"{key} = {tau:g} s is more than {MAX_STIFFNESS:g} times shorter than the step "
                f"dt = {dt:g} s: the simulation cannot resolve it (it acts as no lag); use "
                f'kind = "none" or a smaller dt'
            )
    fastest = float(np.max(np.abs(loop.plant.poles()), initial=0.0))
    if fastest * dt > MAX_STIFFNESS:
        raise ConfigError(
            f"the plant has a mode at {fastest:.3g} rad/s, more than {MAX_STIFFNESS:g} times "
            f"faster than the step dt = {dt:g} s can resolve; use a smaller dt or a reduced model"
        )


def _plant(v: dict[str, Any]) -> LinearPlant:
    if v["kind"] == "quarter-car":
        return QuarterCar(**{k: v[k] for k in ("ms", "mus", "cs", "ks", "kus")}).linear_plant()
    if v["kind"] == "tf":
        return plant_from_tf(v["num"], v["den"])
    return plant_from_ss(v["A"], v["B"], v["C"], v["D"], v["E"])


def _controllers(v: dict[str, dict[str, Any]]) -> dict[str, ControllerSpec]:
    out = {}
    for name, c in v.items():
        if c["kind"] == "imc":
            imc = IMC(c["lambda"], c["order"], c["model"])
            out[name] = ControllerSpec(name, imc, None, c["description"])
        else:
            gains = Gains(c["kc"], c["ti"], c["td"])
            pid = PID(c["derivative"], c["filter_n"])
            out[name] = ControllerSpec(name, pid, gains, c["description"])
    return out


def _signal(v: float | dict[str, Any], where: str, horizon: float) -> PiecewiseConstant:
    if isinstance(v, float):
        return constant(v)
    if v["kind"] == "table":
        return table(v["times"], v["values"], where)
    for key in ("amplitude", "duration"):
        low, high = v[key]
        if not math.isfinite(high - low):
            raise ConfigError(
                f"{where}.{key} must span a finite range, [low, high] (got [{low}, {high}])"
            )
    if v["stop"] is not None and not v["start"] < v["stop"]:
        raise ConfigError(
            f"{where}: need start < stop, s (got start={v['start']:g}, stop={v['stop']:g})"
        )
    if v["start"] >= horizon:
        # a road that begins after the horizon is never seen (a scenario shortened by
        # --set, say): flat over the whole run
        return constant(0.0)
    # the road beyond the horizon is never seen: do not draw it
    stop = horizon if v["stop"] is None else min(v["stop"], horizon)
    amp, dur = tuple(v["amplitude"]), tuple(v["duration"])
    return random_bumps(v["seed"], amp, dur, v["start"], stop, where)


def _scenarios(v: dict[str, dict[str, Any]], sim: dict[str, Any]) -> dict[str, Scenario]:
    out = {}
    for name, s in v.items():
        where = f"scenarios.{name}"
        horizon = sim["horizon"] if s["horizon"] is None else s["horizon"]
        dt = sim["dt"] if s["dt"] is None else s["dt"]
        signals = {
            k: _signal(s[k], f"{where}.{k}", horizon)
            for k in ("setpoint", "force", "road")
            if s[k] is not None
        }
        try:
            out[name] = Scenario(name, horizon, dt, description=s["description"], **signals)
        except ConfigError as exc:  # horizon or dt out of range: say where an inherited one is
            inherited = [f"{k} from simulation.{k}" for k in ("horizon", "dt") if s[k] is None]
            if not inherited:
                raise
            raise ConfigError(f"{exc} ({', '.join(inherited)})") from None
    return out


def _tuning(v: dict[str, Any], data: dict[str, Any]) -> TuningSpec:
    t = v["tuning"]
    return TuningSpec(
        tuner=t["tuner"],
        objective=t["objective"],
        scenario=t["scenario"],
        budget=t["budget"],
        seed=t["seed"],
        jobs=t["jobs"],
        structure=PID(t["derivative"], t["filter_n"]),
        options={str(k): dict(opts) for k, opts in v["tuners"].items()},
        bounds=dict(data.get("bounds", {})),  # as given: `tuning.run.bounds_for` reads them
    )


def _units(v: dict[str, Any]) -> Units:
    y, u = schema.DEFAULT_UNITS[v["plant"]["kind"]]
    given = v["units"]
    return Units(y if given["y"] is None else given["y"], u if given["u"] is None else given["u"])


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


#: largest config file read, bytes (the paper's is 4 kB; an ss plant of 300 states ~2 MB)
MAX_CONFIG = 16 << 20


def load(path: str | Path, overrides: list[str] | None = None) -> Config:
    """Read a TOML config, apply ``--set`` overrides, validate and build it."""
    p = Path(path)
    try:
        text = read_text(p, "config file", MAX_CONFIG)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {str(p)!r} not found (try configs/paper.toml)") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {str(p)!r} cannot be read: {exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    return build(apply_overrides(data, overrides or []), str(p))
