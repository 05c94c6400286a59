"""Config loading: generic plants, defaults, overrides and validation messages."""

import control as ct
import numpy as np
import pytest

from tuning.config import apply_overrides, build, load, parse_override
from tuning.errors import ConfigError

from conftest import PAPER, rel_err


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


@pytest.mark.parametrize(
    "override,message",
    [
        ("plant.kind=fluffy", "plant.kind must be one of"),
        ("controllers.P.kc=true", "controllers.P.kc must be a number"),
        ("controllers.P.ti=-3", "controllers.P.ti must be > 0"),
        ("controllers.P.kcc=3", "did you mean 'kc'"),
        ("controllers.IMC.lambda=0", "controllers.IMC.lambda must be > 0"),
        ("scenarios.1.road={times=[0, 0], values=[1, 2]}", "strictly increasing"),
        ("scenarios.1.force=3", "not both"),
        ("scenarios.2.road.seed=-1", "seed must be an integer >= 0"),
        ("scenarios.1.horizon=0.001", "horizon must be larger than dt"),
        ("plots.groups=[['P', 'nobody']]", "unknown controller 'nobody'"),
        ("plant.ms.x=1", "plant.ms is a value, not a table"),
    ],
)
def test_bad_values_name_the_key(override, message):
    import tomllib

    data = tomllib.loads(PAPER.read_text())
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        build(apply_overrides(data, [override]))
