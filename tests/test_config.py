"""Config loading: generic plants, defaults, overrides, validation messages, the schema."""

import copy
import re
import tomllib

import control as ct
import numpy as np
import pytest

from tuning import schema
from tuning.config import TuningSpec, apply_overrides, build, load, parse_override
from tuning.errors import ConfigError
from tuning.plant import QuarterCar
from tuning.run import problem_from_config
from tuning.units import Units

from conftest import PAPER, ROOT, rel_err

BASE = tomllib.loads(PAPER.read_text())


def test_paper_config_names():
    cfg = load(PAPER)
    assert list(cfg.controllers)[:7] == [
        "P",
        "PI(ZN)",
        "PI(TL)",
        "PID(ZN)",
        "PID(TL)",
        "PID(OPT)",
        "IMC",
    ]
    assert set(cfg.scenarios) == {"1", "2", "2-modified", "A", "B", "C", "D"}
    # the modified scenario 2 has no road before t = 100 s and the same road as 2 after it
    s2m = cfg.scenario("2-modified")
    assert np.all(s2m.inputs()[s2m.time() < 100, 1] == 0)
    assert np.any(s2m.inputs()[s2m.time() >= 100, 1] != 0)


def test_generic_tf_plant_runs_and_matches_python_control():
    # a second-order plant with a PI: y against python-control's feedback + forced_response
    data = {
        "plant": {"kind": "tf", "num": [2.0], "den": [1.0, 0.8, 4.0]},
        "actuator": {"tau": 0.5},
        "sensor": {"tau": 0.1},
        "controllers": {"PI": {"kc": 0.3, "ti": 5.0}},
        "scenarios": {"step": {"setpoint": 1.0, "horizon": 30.0, "dt": 0.01}},
    }
    cfg = build(data)
    r = cfg.controller("PI").simulate(cfg.loop, cfg.scenario("step"), trajectories=True)
    s = ct.tf("s")
    sys = ct.feedback(
        ct.tf([1], [0.5, 1]) * 0.3 * (1 + 1 / (5 * s)) * ct.tf([2.0], [1, 0.8, 4]),
        ct.tf([1], [0.1, 1]),
    )
    t = r.t
    ref = ct.forced_response(sys, t, 1.0 + 0 * t).outputs
    assert rel_err(r.y[0], ref) < 1e-6


def test_ss_plant_with_disturbance_column():
    data = {
        "plant": {"kind": "ss", "A": [[0, 1], [-4, -0.8]], "B": [0, 2], "C": [1, 0], "E": [0, 1]},
        "controllers": {"P": {"kc": 1.0}},
        "scenarios": {"s": {"setpoint": 0.0, "road": 1.0, "horizon": 50.0}},
    }
    cfg = build(data)
    r = cfg.controller("P").simulate(cfg.loop, cfg.scenario("s"))
    # static: y = (E d + B u)/4 with u = -kc y (sensor and actuator static gains are 1):
    # 4 y = 1 - 2 y  ->  y = 1/6
    assert r["steady_state"][0] == pytest.approx(1 / 6, rel=1e-12)


def test_parse_override_values():
    assert parse_override("plant.ms=2500") == (["plant", "ms"], 2500)
    assert parse_override("plant.kind=tf") == (["plant", "kind"], "tf")
    assert parse_override('controllers."PI(ZN)".ti=30.5') == (["controllers", "PI(ZN)", "ti"], 30.5)
    path, value = parse_override("scenarios.1.setpoint={times=[0, 10], values=[0.05, 0.1]}")
    assert path == ["scenarios", "1", "setpoint"] and value == {
        "times": [0, 10],
        "values": [0.05, 0.1],
    }


def _error(override: str) -> str:
    """The one-line message the paper's config with ``override`` gets."""
    with pytest.raises(ConfigError) as info:
        build(apply_overrides(BASE, [override]))
    text = str(info.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize(
    "override,message",
    [
        ("plant.kind=fluffy", "plant.kind must be one of 'quarter-car', 'tf', 'ss' (got 'fluffy')"),
        ("plant.kind=quartercar", "did you mean 'quarter-car'?"),
        ("plant.ms=-1", "plant.ms must be a finite number > 0 (got -1)"),
        ("plant.cs=-1", "plant.cs must be a finite number >= 0 (got -1)"),
        ("plant.mss=1", "unknown key 'plant.mss'; did you mean 'ms'?"),
        ("plant.ms=inf", "plant.ms must be a finite number > 0 (got inf)"),
        ("controllers.P.kc=true", "controllers.P.kc must be a finite number (got True)"),
        ("controllers.P.ti=-3", "controllers.P.ti must be a finite number > 0 (got -3)"),
        ("controllers.P.td=-3", "controllers.P.td must be a finite number >= 0 (got -3)"),
        ("controllers.P.kcc=3", "unknown key 'controllers.P.kcc'; did you mean 'kc'?"),
        ("controllers.P.derivative='err'", "controllers.P.derivative must be one of 'error'"),
        ("controllers.IMC.lambda=0", "controllers.IMC.lambda must be a finite number > 0 (got 0)"),
        ("controllers.IMC.order=0", "controllers.IMC.order must be an integer >= 1 (got 0)"),
        (
            "controllers.IMC.kc=1",
            "unknown key 'controllers.IMC.kc' for kind = 'imc' (it is a key of kind = 'pid')",
        ),
        (
            "controllers.X.ti=3",
            "controllers.X.kc is required (proportional gain Kc; e.g. kc = 1e5)",
        ),
        ("controllers.X.kind='lqr'", "controllers.X.kind must be one of 'pid', 'imc'"),
        ("actuator.tau=0", "actuator.tau must be a finite number > 0 (got 0)"),
        ("sensor.tauu=1", "unknown key 'sensor.tauu'; did you mean 'tau'?"),
        ("simulation.dt=-0.1", "simulation.dt must be a finite number > 0 (got -0.1)"),
        ("scenarios.1.road={times=[0, 0], values=[1, 2]}", "strictly increasing"),
        ("scenarios.1.road={times=[0, 1]}", "scenarios.1.road.values is required"),
        (
            "scenarios.1.road={kind='bumpy'}",
            "scenarios.1.road.kind must be one of 'table', 'random'",
        ),
        ("scenarios.1.setpoint=[1]", "scenarios.1.setpoint must be a number, a table"),
        ("scenarios.1.setpoint=nan", "scenarios.1.setpoint must be a finite number (got nan)"),
        (
            "scenarios.1.force=3",
            "scenarios.1: give setpoint (closed loop) or force (open loop), not both",
        ),
        ("scenarios.2.road.seed=-1", "scenarios.2.road.seed must be an integer >= 0 (got -1)"),
        ("scenarios.2.road.seeds=1", "unknown key 'scenarios.2.road.seeds'; did you mean 'seed'?"),
        ("scenarios.2.road.amplitude=[1]", "scenarios.2.road.amplitude must be a pair [low, high]"),
        ("scenarios.2.road.amplitude=[-1e308, 1e308]", "must span a finite range"),
        ("scenarios.1.horizon=0.001", "horizon must be larger than dt"),
        ("scenarios.Z.description='no input'", "scenarios.Z needs setpoint = ... (closed loop)"),
        ("plots.groups=[['P', 'nobody']]", "unknown controller 'nobody'"),
        ("plots.group=[]", "unknown key 'plots.group'; did you mean 'groups'?"),
        ("plant.ms.x=1", "plant.ms is a value, not a table"),
        ("tuning.budget=0", "tuning.budget must be an integer >= 1 (got 0)"),
        ("tuning.seed=1.5", "tuning.seed must be an integer >= 0 (got 1.5)"),
        ("tuning.scenario=[1]", "tuning.scenario must be a name"),
        ("tuning.tunr='de'", "unknown key 'tuning.tunr'; did you mean 'tuner'?"),
        ("tuners.ga=3", "tuners.ga must be a table"),
        ("bounds.kc=[1, 2, 3]", "bounds.kc must be a pair [low, high] of finite numbers"),
        ("bounds.kc=[nan, 1]", "bounds.kc must be a pair [low, high] of finite numbers"),
        ("bounds.log_kc=1", "bounds.log_kc must be true or false (got 1)"),
        ("units.y=1", "units.y must be a string in quotes (got 1)"),
        ("units.x='m'", "unknown key 'units.x'; valid: y, u"),
        ("titel='x'", "unknown key 'titel'; did you mean 'title'?"),
    ],
)
def test_bad_values_name_the_key(override, message):
    assert message in _error(override)


def test_unknown_top_level_key_names_the_valid_ones():
    text = _error("plotz.groups=[]")
    assert text.startswith("unknown key 'plotz'; did you mean 'plots'? (valid: title, plant, ")


# ---- the schema drives validation, hints and the reference ----


def test_docs_config_md_is_generated_from_the_schema():
    # docs/config.md is the output of schema.markdown(); regenerate it with schema.REGENERATE
    text = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    assert text == schema.markdown(), f"docs/config.md is stale; run: {schema.REGENERATE}"


def _tables():
    """Every table of the schema with a path at which the paper's config can reach it."""
    return [
        ("plant", schema.QUARTER_CAR, {}),
        ("plant", schema.TF, {"kind": "tf", "num": [1.0], "den": [1.0, 1.0]}),
        ("plant", schema.SS, {"kind": "ss", "A": [[-1.0]], "B": [1.0], "C": [1.0]}),
        ("actuator", schema.ACTUATOR.tables["lag"], {}),
        ("actuator", schema.ACTUATOR.tables["none"], {"kind": "none"}),
        ("sensor", schema.SENSOR.tables["lag"], {}),
        ("sensor", schema.SENSOR.tables["none"], {"kind": "none"}),
        ("simulation", schema.SIMULATION, {}),
        ("controllers.P", schema.PID_TABLE, {"kc": 1.0}),
        ("controllers.IMC", schema.IMC_TABLE, {"kind": "imc"}),
        ("scenarios.1", schema.SCENARIO, {"setpoint": 0.05}),
        ("scenarios.1.setpoint", schema.SIGNAL_TABLE, {"times": [0.0], "values": [1.0]}),
        ("scenarios.1.road", schema.RANDOM_ROAD, {"kind": "random"}),
        ("plots", schema.PLOTS, {}),
        ("tuning", schema.TUNING, {}),
        ("bounds", schema.BOUNDS, {}),
        ("units", schema.UNITS, {}),
    ]


def _with_table(path, tbl):
    data = copy.deepcopy(BASE)
    *parents, last = path.split(".")
    node = data
    for k in parents:
        node = node.setdefault(k, {})
    node[last] = copy.deepcopy(tbl)
    return data


def test_actuator_and_sensor_may_be_absent():
    cfg = build(
        {
            "plant": {"kind": "tf", "num": [1.0], "den": [1.0, 1.0]},
            "actuator": {"kind": "none"},
            "sensor": {"kind": "none"},
        }
    )
    assert cfg.loop.tau_v is None and cfg.loop.tau_m is None
    with pytest.raises(ConfigError, match="it is a key of kind = 'lag'"):
        build({"actuator": {"kind": "none", "tau": 1.0}})


@pytest.mark.parametrize("path,table,minimal", _tables(), ids=lambda x: getattr(x, "path", None))
def test_every_key_is_documented_and_checked(path, table, minimal):
    # every key has a description; a misspelt key gets a did-you-mean naming it, with the full
    # dotted path; a bounded number below its bound gets the "finite number > low" message
    build(_with_table(path, minimal))  # the minimal table is valid
    for key in table.keys:
        assert key.doc, f"{path}.{key.name} has no description"
        with pytest.raises(ConfigError, match=re.escape(f"did you mean {key.name!r}")) as info:
            build(_with_table(path, {**minimal, key.name + "x": 1}))
        assert f"unknown key '{path}.{key.name}x'" in str(info.value)
        t = key.type
        if isinstance(t, schema.Number) and t.low is not None:
            bad = t.low - 1.0
            with pytest.raises(ConfigError) as info:
                build(_with_table(path, {**minimal, key.name: bad}))
            op = ">" if t.strict else ">="
            assert (
                str(info.value)
                == f"{path}.{key.name} must be a finite number {op} {t.low:g} (got {bad!r})"
            )


def test_defaults_come_from_the_schema():
    # an empty config builds the schema's defaults
    cfg = build({})
    assert cfg.loop.tau_v == schema.ACTUATOR.tables["lag"].key("tau").default
    assert cfg.loop.tau_m == schema.SENSOR.tables["lag"].key("tau").default
    qc = QuarterCar(**{k.name: k.default for k in schema.QUARTER_CAR.keys if k.name != "kind"})
    assert np.array_equal(cfg.loop.plant.A, qc.linear_plant().A)
    assert cfg.tuning == TuningSpec()
    for key in schema.TUNING.keys:
        if key.name in ("derivative", "filter_n"):
            continue
        assert getattr(cfg.tuning, key.name) == key.default
    assert cfg.tuning.structure.derivative == schema.TUNING.key("derivative").default
    assert cfg.controllers == {} and cfg.scenarios == {} and cfg.plot_groups == []
    # scenario defaults from [simulation]
    cfg = build({"simulation": {"dt": 0.5, "horizon": 7.0}, "scenarios": {"s": {"setpoint": 1}}})
    assert (cfg.scenario("s").dt, cfg.scenario("s").horizon) == (0.5, 7.0)


def test_random_road_stops_at_the_horizon_by_default():
    road = {"kind": "random", "seed": 1, "duration": [1.0, 2.0]}
    cfg = build({"scenarios": {"s": {"setpoint": 0, "road": road, "horizon": 20.0}}})
    times = cfg.scenario("s").road.times
    assert times[0] == 0.0 and times[-1] == 20.0  # the window is [start, horizon]


def test_paper_config_digest_and_data_are_untouched():
    # the loader fills defaults in its own objects, never in the data the digest is taken of
    data = copy.deepcopy(BASE)
    cfg = build(data)
    assert cfg.data is data and data == BASE
    assert cfg.digest == build(copy.deepcopy(BASE)).digest


# ---- [units] ----


@pytest.mark.parametrize(
    "plant,units",
    [
        ({}, Units("m", "N")),
        ({"kind": "tf", "num": [1.0], "den": [1.0, 1.0]}, Units("", "")),
        ({"kind": "ss", "A": [[-1.0]], "B": [1.0], "C": [1.0]}, Units("", "")),
    ],
)
def test_units_default_by_plant_kind(plant, units):
    assert build({"plant": plant}).units == units


def test_units_given_override_the_default_one_by_one():
    assert build({"units": {"y": "mm"}}).units == Units("mm", "N")
    tf = {"kind": "tf", "num": [1.0], "den": [1.0, 1.0]}
    assert build({"plant": tf, "units": {"y": "K", "u": "W"}}).units == Units("K", "W")
    assert load(PAPER).units == Units("m", "N")


# ---- the default scenario ----


def _scenarios(*names_open):
    return {n: ({"force": 1.0} if is_open else {"setpoint": 1.0}) for n, is_open in names_open}


def test_default_scenario_from_tuning_or_file_order():
    assert load(PAPER).default_scenario() == "1"
    assert load(PAPER).default_scenario(closed_loop=True) == "1"
    cfg = build({"scenarios": _scenarios(("A", True), ("z", False), ("b", False))})
    assert cfg.tuning.scenario is None
    assert cfg.default_scenario() == "A"  # first in file order
    assert cfg.default_scenario(closed_loop=True) == "z"  # first with a setpoint
    cfg = build({"scenarios": _scenarios(("A", True), ("b", False)), "tuning": {"scenario": "b"}})
    assert cfg.default_scenario() == "b" == cfg.default_scenario(closed_loop=True)
    # a bare integer names the scenario of that name
    assert (
        build({"scenarios": _scenarios(("1", False)), "tuning": {"scenario": 1}}).tuning.scenario
        == "1"
    )


def test_default_scenario_errors_say_what_to_add():
    with pytest.raises(
        ConfigError, match=r"^x.toml defines no scenario; add e.g. \[scenarios.step\]"
    ):
        build({}, "x.toml").default_scenario()
    cfg = build({"scenarios": _scenarios(("A", True))}, "x.toml")
    assert cfg.default_scenario() == "A"
    with pytest.raises(
        ConfigError, match=r"^x.toml defines no closed-loop scenario; add e.g. \[scen"
    ):
        cfg.default_scenario(closed_loop=True)
    cfg = build({"scenarios": _scenarios(("A", True), ("1", False)), "tuning": {"scenario": "A"}})
    with pytest.raises(ConfigError, match="'A' is an open-loop scenario.*: '1'$"):
        cfg.default_scenario(closed_loop=True)
    cfg = build({"scenarios": _scenarios(("one", False)), "tuning": {"scenario": "onee"}})
    with pytest.raises(ConfigError, match="unknown scenario 'onee'; did you mean 'one'"):
        cfg.default_scenario()


def test_problem_tunes_on_the_default_scenario():
    data = copy.deepcopy(BASE)
    del data["tuning"]["scenario"]
    data["scenarios"] = {
        "A": BASE["scenarios"]["A"],
        "2": BASE["scenarios"]["2"],
        **BASE["scenarios"],
    }
    problem = problem_from_config(build(data), jobs=1)
    assert problem.scenario.name == "2"  # A is open loop
    assert problem_from_config(build(data), scenario="1", jobs=1).scenario.name == "1"
