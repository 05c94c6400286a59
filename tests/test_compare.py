"""The comparison harness: summaries, the command, and a golden run against silent drift."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tuning import compare
from tuning.config import load

from conftest import PAPER

GOLDEN = Path(__file__).parent / "golden" / "compare_small.json"


def _record(tuner, seed, costs, times=None):
    return {
        "tuner": tuner,
        "seed": seed,
        "scenario": "1",
        "objective": "ise",
        "gains": {"kc": 1.0, "ti": 2.0, "td": 3.0},
        "cost": min(costs),
        "n_evals": len(costs),
        "n_penalised": 0,
        "wall_time_s": 1.0,
        "trace_cost": costs,
        "trace_time": times or [0.1 * (i + 1) for i in range(len(costs))],
        "info": {},
        "structure": {"derivative": "error", "filter_n": None},
    }


def test_summary_counts_evaluations_to_within_one_percent():
    # best of any tuner: 1.0; within 1 %: cost <= 1.01
    recs = [
        _record("a", 0, [5.0, 2.0, 1.005, 1.0]),  # reaches at evaluation 3 (t = 0.3 s)
        _record("a", 1, [5.0, 1.2, 1.1, 1.02]),  # never
        _record("b", 0, [1.009, 3.0]),  # at evaluation 1 (t = 0.1 s)
    ]
    (g,) = compare.summarise(recs)
    assert g["best_cost"] == 1.0
    a, b = g["tuners"]["a"], g["tuners"]["b"]
    assert a["reached_1pct"] == 1 and a["seeds"] == 2 and a["evals_to_1pct_median"] == 3.0
    assert a["time_to_1pct_s_median"] == pytest.approx(0.3)
    assert a["cost_median"] == pytest.approx((1.0 + 1.02) / 2)
    assert b["reached_1pct"] == 1 and b["seeds"] == 1 and b["evals_to_1pct_median"] == 1.0


def test_plan_gives_rules_one_seed():
    cells = compare.plan(["ziegler-nichols", "de"], 3, ["1", "2"], ["ise"])
    assert len(cells) == 2 * (1 + 3)
    with pytest.raises(Exception, match="seeds must be"):
        compare.plan(["de"], 0, ["1"], ["ise"])


def _small_run():
    # a short horizon and budget, fixed seeds: seconds, yet every tuner really runs
    cfg = load(PAPER, ["scenarios.1.horizon=30.0"])
    cells = compare.plan(
        ["ziegler-nichols", "random", "ga", "de", "bayes"], 2, ["1"], ["ise", "itae"]
    )
    recs = compare.run(cfg.data, cells, 64, jobs=2)
    return [
        {k: r[k] for k in ("tuner", "seed", "objective", "cost", "gains", "n_evals")} for r in recs
    ]


@pytest.mark.slow
def test_golden_comparison_has_not_drifted():
    # expected values: recorded by this test with TUNING_UPDATE_GOLDEN=1 (re-record only after
    # an intended change of a tuner, the simulator or the config); 1e-9 relative
    got = _small_run()
    if os.environ.get("TUNING_UPDATE_GOLDEN"):
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
        pytest.skip("golden file rewritten")
    expected = json.loads(GOLDEN.read_text())
    assert [(r["tuner"], r["seed"], r["objective"]) for r in got] == [
        (r["tuner"], r["seed"], r["objective"]) for r in expected
    ]
    for g, e in zip(got, expected, strict=True):
        where = f"{e['tuner']} seed {e['seed']} {e['objective']}"
        assert g["n_evals"] == e["n_evals"], where
        assert g["cost"] == pytest.approx(e["cost"], rel=1e-9), where
        for k in ("kc", "ti", "td"):
            assert g["gains"][k] == pytest.approx(e["gains"][k], rel=1e-9), where


def test_cli_compare_json_and_files(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parent))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tuning.cli",
            "compare",
            str(PAPER),
            "--tuners",
            "random",
            "de",
            "--seeds",
            "2",
            "--budget",
            "60",
            "--set",
            "scenarios.1.horizon=30.0",
            "--set",
            "tuners.de.popsize=4",
            "--json",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    (g,) = doc["summary"]
    assert set(g["tuners"]) == {"random", "de"} and g["tuners"]["de"]["seeds"] == 2
    full = json.loads((tmp_path / "compare.json").read_text())
    assert len(full["cells"]) == 4 and all(c["n_evals"] <= 60 for c in full["cells"])
    assert (tmp_path / "convergence-1-ise.png").stat().st_size > 10_000
    assert list((tmp_path / "responses-1-ise").glob("*.png"))


def test_cli_compare_bad_input():
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "tuning.cli",
            "compare",
            str(PAPER),
            "--tuners",
            "dee",
            "--budget",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and "did you mean 'de'" in p.stderr and "Traceback" not in p.stderr
