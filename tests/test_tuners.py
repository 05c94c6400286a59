"""The tuners: conformance of every registered one, the rules against Table 3, the optimisers
against the paper's GA PID, plugins."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tuning.config import load
from tuning.errors import ConfigError
from tuning.objectives import resolve
from tuning.problem import Bounds, Problem
from tuning.run import problem_from_config, run_tuner
from tuning.testing import check_tuner, small_problem
from tuning.tuners import TUNERS, make_tuner, ultimate_point

from conftest import PAPER

# the paper's GA PID (Table 3) on scenario 1, ideal derivative: ISE 8.4489e-4 m^2 s, computed
# by this simulator and checked against python-control in test_simulate.py
PAPER_GA_ISE = 8.4489e-4


@pytest.mark.parametrize("name", TUNERS.names())
def test_every_registered_tuner_conforms(name):
    check_tuner(make_tuner(name))


def test_plugin_tuners_conform():
    check_tuner(make_tuner("plugins_for_tests:CenterTuner"))
    check_tuner(make_tuner("plugins_for_tests:function_tuner"))


def test_ultimate_point_is_the_phase_crossover(paper):
    # by definition: at w = 2 pi / Pu the path Gv Gp Gm has phase -180 deg and |L| = 1/Ku;
    # the paper: Kcr = 1.9e7 (its Table 3 implies 1.97e7), Pcr = 2.85 s
    ku, pu = ultimate_point(paper.loop)
    L = paper.loop.path()(2j * np.pi / pu)
    # 1e-9: margin's crossover is a simple root found by np.roots (backward stable: the root
    # moves by its condition times u, far below 1e-9 for this well-separated root), ku is
    # 1/|L| there, and re-evaluating at 2 pi / pu shifts w by <= 2 u, which |L| and the phase
    # feel times d ln|L| / d ln w <= 6 (the path's relative degree); Horner adds ~1e-14.
    # (Measured: both exactly 0 here and with OpenBLAS Haswell/Prescott kernels.)
    assert abs(L.imag) < 1e-9 * abs(L) and L.real < 0
    assert ku * abs(L) == pytest.approx(1.0, rel=1e-9)
    assert ku == pytest.approx(1.97e7, rel=0.01)
    assert pu == pytest.approx(2.85, rel=0.003)


@pytest.mark.parametrize(
    "controller,expected",
    [("P", (98500, None, None)), ("PI", (88650, 23.79, None)), ("PID", (118200, 14.27, 0.357))],
)
def test_ziegler_nichols_rows_of_table3(paper, controller, expected):
    # the rule with the paper's detuning (Kc / 100, ti * 10) gives Table 3's Z-N rows; 0.3 %:
    # the paper rounds Pcr to 2.85 s while its ti and td imply 2.854-2.856 s
    ku, pu = ultimate_point(paper.loop)
    g = make_tuner(
        "ziegler-nichols", {"controller": controller, "kc_divisor": 100, "ti_factor": 10}
    ).gains(ku, pu)
    for ours, theirs in zip((g.kc, g.ti, g.td), expected, strict=True):
        if theirs is None:
            assert ours is None
        else:
            assert ours == pytest.approx(theirs, rel=0.003)


def test_tyreus_luyben_rule_is_not_table3(paper):
    # T-L: Kc = Ku/2.2 (PID), Ku/3.2 (PI), ti = 2.2 Pu, td = Pu/6.3; Table 3's Kc = 197,000 is
    # Ku/100 without the rule's factor (documented in the README); ti and td do follow the rule
    ku, pu = ultimate_point(paper.loop)
    g = make_tuner(
        "tyreus-luyben", {"controller": "PID", "kc_divisor": 100, "ti_factor": 10}
    ).gains(ku, pu)
    # the rule is a few correctly rounded divisions of the same ku: <= 4 u, 1e-12 on any CPU
    assert g.kc == pytest.approx(ku / 2.2 / 100, rel=1e-12)
    assert g.kc / 197000 == pytest.approx(1 / 2.2, rel=0.003)
    assert g.ti == pytest.approx(62.8, rel=0.003)
    assert g.td == pytest.approx(0.453, rel=0.003)


@pytest.mark.slow
@pytest.mark.parametrize("name,budget", [("ga", 3000), ("de", 2000), ("bayes", 1000)])
def test_optimisers_beat_the_papers_ga_pid(paper, name, budget):
    # a good tuner beats the paper's GA PID on its own objective by several percent
    # (the full 5-seed medians are in the README); here one seed, a reduced budget
    problem = problem_from_config(paper, budget=budget, jobs=2)
    r = run_tuner(make_tuner(name, paper.tuning.options.get(name, {})), problem, seed=0)
    assert r.cost < 0.95 * PAPER_GA_ISE
    assert r.n_evals <= budget


def test_custom_objective_changes_what_is_optimised():
    a = small_problem(150)
    b = small_problem(150)
    b.objective = resolve("plugins_for_tests:overshoot_then_ise")
    de = make_tuner("de", {"popsize": 5})
    ra, rb = run_tuner(de, a, 1), run_tuner(de, b, 1)
    assert ra.gains != rb.gains
    # each wins on its own objective
    Ka, Kb = ra.gains.as_row()[None], rb.gains.as_row()[None]
    c = small_problem(10)
    c.objective = resolve("plugins_for_tests:overshoot_then_ise")
    assert c.evaluate(Kb)[0] <= c.evaluate(Ka)[0]
    d = small_problem(10)
    assert d.evaluate(Ka)[0] <= d.evaluate(Kb)[0]


@pytest.mark.parametrize(
    "spec,reason",
    [
        ("plugins_for_tests:nan_for_slow_loops", "objective returned NaN"),
        ("plugins_for_tests:raises_for_large_gain", "objective raised ValueError"),
    ],
)
def test_failing_candidates_get_a_penalty_and_a_reason(spec, reason):
    p = small_problem(96)
    p.objective = resolve(spec)
    r = run_tuner(make_tuner("random", {"batch": 32}), p, 0)
    assert r.n_evals == 96  # the run went on
    assert r.penalties.get(reason, 0) > 0
    assert r.n_penalised == sum(r.penalties.values())
    reasons = r.history["reason"]
    for cost, why in zip(r.history["cost"], reasons, strict=True):
        assert (cost == 1e10) == bool(why)


def test_history_and_budget_are_counted_by_the_problem():
    p = small_problem(70)
    r = run_tuner(make_tuner("random", {"batch": 32}), p, 0)
    assert r.n_evals == 70 and len(r.history["cost"]) == 70
    assert r.history["batch"] == [0] * 32 + [1] * 32 + [2] * 6
    assert r.cost == min(r.history["cost"])


def test_bayes_study_in_sqlite_resumes(tmp_path):
    import optuna

    url = f"sqlite:///{tmp_path / 'study.db'}"
    for _ in range(2):
        run_tuner(make_tuner("bayes", {"storage": url, "batch": 4}), small_problem(12), 0)
    study = optuna.load_study(study_name="tuning", storage=url)
    assert len(study.trials) == 24 and all(t.value is not None for t in study.trials)


@pytest.mark.parametrize(
    "spec,message",
    [
        ("plugins_for_tests:wrong_shape", "returned shape"),
        ("plugins_for_tests:nan_cost", "returned NaN"),
        ("no_such_module:f", "failed to import"),
        ("plugins_for_tests:missing", "has no 'missing'"),
        ("plugins_for_tests:this_is_not_callable", "not a function"),
        ("isee", "did you mean 'ise'"),
    ],
)
def test_bad_objectives(spec, message):
    with pytest.raises(ConfigError, match=message):
        p = small_problem(10)
        p.objective = resolve(spec)
        p.evaluate(np.array([[2e4, 40.0, 7.0], [1e4, 30.0, 5.0]]))


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"kc": (1e5, 1e3), "ti": (1, 2), "td": (0, 1)}, "low < high"),
        ({"kc": (0.0, 1e3), "ti": (1, 2), "td": (0, 1)}, "log-scale"),
        ({"kc": (1.0, 1e3), "ti": (0, 2), "td": (0, 1)}, "bounds.ti must be > 0"),
        ({"kc": (1.0, 1e3), "ti": (1, 2), "td": (-1, 1)}, "bounds.td must be >= 0"),
    ],
)
def test_bad_bounds(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        Bounds(**kwargs)


def test_bounds_round_trip():
    b = Bounds((1e2, 1e6), (1.0, 100.0), (0.0, 10.0))
    U = np.random.default_rng(0).random((50, 3))
    # log/exp and affine maps there and back, U in [0, 1]: a few roundings of numbers of order
    # ln(1e4) ~ 10 (numpy's SIMD exp/log are within 4 ulp on any CPU): ~1e-14 absolute
    np.testing.assert_allclose(b.to_unit(b.from_unit(U)), U, atol=1e-12)


def test_budget_below_one_is_rejected(paper):
    with pytest.raises(ConfigError, match="budget must be an integer >= 1"):
        Problem(paper.loop, paper.scenario("1"), resolve("ise"), Bounds((1, 2), (1, 2), (0, 1)), 0)


def test_registry_refuses_duplicates():
    from tuning.tuners import register_tuner

    with pytest.raises(ConfigError, match="registered twice"):
        register_tuner("ga")(type("Again", (), {"tune": lambda self, p, r: None}))


def test_unknown_tuner_option():
    with pytest.raises(ConfigError, match="did you mean 'population'"):
        make_tuner("ga", {"populaton": 10})


def run_cli(*args):
    import os
    from pathlib import Path

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parent))
    p = subprocess.run(
        [sys.executable, "-m", "tuning.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    return p.returncode, p.stdout, p.stderr


def test_cli_tune_json_and_replay(tmp_path):
    code, out, err = run_cli(
        "tune",
        str(PAPER),
        "--tuner",
        "de",
        "--budget",
        "300",
        "--seed",
        "1",
        "--json",
        "--out",
        str(tmp_path),
        "--set",
        "tuners.de.popsize=5",
    )
    assert code == 0, err
    doc = json.loads(out)
    assert doc["tuner"] == "de" and doc["objective"] == "ise" and doc["n_evals"] <= 300
    assert set(doc["gains"]) == {"kc", "ti", "td"}
    # the best gains re-simulated alone (1-lane kernel) against their cost in a batch (16
    # lanes): bit-identical wherever measured, but only rounding is guaranteed (LLVM may fuse
    # multiply-adds differently per code shape; see test_batch_equals_one_by_one_and_parallel):
    # 2 x 30,000 steps x kappa(V) (< 1e5 for tuned PIDs) x gamma(9) = 6e-6, hence 1e-5
    assert doc["metrics"]["ise"] == pytest.approx(doc["cost"], rel=1e-5)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["seed"] == 1 and len(saved["history"]["cost"]) == doc["n_evals"]
    assert saved["config_digest"] == load(PAPER, ["tuners.de.popsize=5"]).digest
    # replay: tuning simulate gives the same ISE for the saved gains
    code, out, err = run_cli("simulate", str(PAPER), "--result", str(tmp_path), "--json")
    assert code == 0, err
    assert json.loads(out)["controllers"]["tuned(de)"]["ise"] == pytest.approx(
        doc["cost"], rel=1e-5
    )  # as above


def test_cli_rules_report_the_ultimate_point():
    code, out, err = run_cli("tune", str(PAPER), "--tuner", "ziegler-nichols", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["ku"] == pytest.approx(1.97e7, rel=0.01) and doc["n_evals"] == 1
    assert doc["gains"]["kc"] == pytest.approx(118200, rel=0.003)


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--tuner", "gaa"], "did you mean 'ga'"),
        (["--objective", "nope"], "unknown objective 'nope'"),
        (["--budget", "0"], "budget must be an integer >= 1"),
        (["--set", "bounds.kc=[1e5, 1e3]"], "low < high"),
        (["--set", "bounds.kc=[-1, 1e3]"], "log-scale"),
        (["--scenario", "A"], "open loop"),
        (["--objective", "plugins_for_tests:nan_cost"], "returned NaN"),
        (["--objective", "plugins_for_tests:exits"], "raised SystemExit(0)"),
        # tuner options of the wrong type or range are refused before any evaluation
        (["--tuner", "de", "--set", "tuners.de.strategy='bogus'"], "strategy must be one of"),
        (["--tuner", "de", "--set", "tuners.de.mutation=5"], "mutation must be a number in"),
        (["--tuner", "de", "--set", "tuners.de.tol='x'"], "tol must be a finite number"),
        (["--tuner", "ga", "--set", "tuners.ga.tournament=100000000"], "tournament must be"),
        (["--tuner", "ga", "--set", "tuners.ga.cxpb='a'"], "cxpb must be a finite number"),
        (["--tuner", "bayes", "--set", "tuners.bayes.storage=3"], "storage must be a string"),
        (
            ["--set", "tuning.objective={name='overshoot-penalty', limit='x'}"],
            "limit must be a finite number",
        ),
        (["--set", "tuning.objective={name='weighted', weights=[1]}"], "needs weights, a table"),
        (["--out", "/dev/null"], "is a file, not a directory"),
    ],
)
def test_cli_tune_bad_input(extra, message):
    code, out, err = run_cli("tune", str(PAPER), "--budget", "20", *extra)
    assert code == 2, err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_cli_list():
    code, out, _ = run_cli("list")
    assert code == 0
    for name in (
        "ga",
        "de",
        "bayes",
        "random",
        "ziegler-nichols",
        "tyreus-luyben",
        "ise",
        "itae",
        "weighted",
    ):
        assert f"  {name} " in out


def test_a_config_error_inside_a_library_stays_one_line(monkeypatch):
    # SciPy's DE wraps what its vectorised callback raises in a RuntimeError; run_tuner
    # unwraps it so that bad input found while scoring is still a ConfigError
    import tuning.problem as problem_module

    def bad(*args, **kwargs):
        raise ConfigError("found while scoring")

    problem = problem_from_config(load(PAPER), budget=60, jobs=1)
    monkeypatch.setattr(problem_module, "simulate", bad)
    with pytest.raises(ConfigError, match="found while scoring"):
        run_tuner(make_tuner("de"), problem, 0)


def test_trajectory_objectives_are_scored_in_bounded_chunks(monkeypatch):
    # an objective reading y and u at a batch of 64 on a 30,001-sample scenario would hold
    # 64 · 30,001 · 16 B = 31 MB; with the limit at 16 candidates' worth (7.7 MB) it is scored
    # 16 at a time, to the same costs
    import tuning.problem as problem_module
    from tuning.objectives import Objective

    seen = []

    def peak_y(resp):
        seen.append(resp.size)
        return np.max(np.abs(np.nan_to_num(resp.y)), axis=1)  # unstable rows: penalised anyway

    obj = Objective("peak", peak_y, trajectories=True)
    cfg = load(PAPER)
    # near the ISE optimum (19,539 N/m, 40.76 s, 6.79 s): all 64 loops stable, so every chunk
    # and the whole batch are stepped in full 16-lane blocks
    K = np.array([19539.0, 40.76, 6.79]) * np.random.default_rng(0).uniform(0.9, 1.1, (64, 3))

    def costs(limit):
        monkeypatch.setattr(problem_module, "TRAJECTORY_BYTES", limit)
        p = Problem(cfg.loop, cfg.scenario("1"), obj, Bounds.from_ultimate(1.971e7, 2.85), 64)
        return p.evaluate(K)

    whole = costs(1 << 40)
    seen.clear()
    chunked = costs(16 * 16 * 30001)
    assert seen == [16, 16, 16, 16] and np.all(whole < 1e10)  # none penalised (unstable)
    # exact: chunks of 16 run the same 16-lane kernel as the whole batch does, on the same
    # data, with one BLAS thread, in one process — the same floating-point operations
    np.testing.assert_array_equal(chunked, whole)
