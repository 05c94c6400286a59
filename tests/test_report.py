"""Text tables, figures and the compare report: numbers, units, time windows, compactness."""

import io
import json
import math

import numpy as np
import pytest

from tuning import comparison as compare
from tuning import report
from tuning.config import ControllerSpec, build, load
from tuning.controllers import Gains
from tuning.errors import ConfigError
from tuning.progress import ProgressBar
from tuning.units import SUSPENSION, Units

from conftest import PAPER

#: a generic plant without units: 2 / (s² + 0.8 s + 4), a PID with a gain that is not an integer
TF = {
    "plant": {"kind": "tf", "num": [2.0], "den": [1.0, 0.8, 4.0]},
    "actuator": {"tau": 0.5},
    "sensor": {"tau": 0.1},
    "controllers": {"PID": {"kc": 1.41, "ti": 5.0, "td": 0.1}},
    "scenarios": {"step": {"setpoint": 1.0, "horizon": 30.0, "dt": 0.01}},
}
NONE = Units("", "")


# ---- numbers ----


@pytest.mark.parametrize(
    "x,text",
    [
        # expected: the rule of `report.sig` (5 significant digits; fixed point for
        # 1e-3 <= |x| < 1e9, trailing zeros dropped, separators from 10,000; else scientific)
        (1.41, "1.41"),
        (40.0, "40"),
        (19539.2, "19,539"),
        (197000.0, "197,000"),
        (2191.34, "2191.3"),
        (99999.7, "100,000"),  # rounding carries into the next decade
        (0.00084489, "8.4489e-4"),
        (-0.0064818, "-0.0064818"),
        (1e10, "1e10"),
        (0.0, "0"),
        (None, "—"),
        (math.inf, "—"),
        (math.nan, "—"),
    ],
)
def test_numbers_keep_their_significant_digits(x, text):
    assert report.sig(x) == text


def test_fewer_digits_on_request():
    # expected: 4 significant digits of 134.7326 (rule of `report.sig`)
    assert report.sig(134.7326, 4) == "134.7"


# ---- units ----


def _tf_results(trajectories=False):
    cfg = build(TF)
    sc = cfg.scenario("step")
    spec = cfg.controller("PID")
    return sc, {"PID": (spec.gains, spec.simulate(cfg.loop, sc, trajectories))}


def test_tables_of_a_unitless_plant_have_no_suspension_units():
    sc, results = _tf_results()
    text = report.closed_loop_tables(sc, results, units=NONE)
    headers = [line for line in text.splitlines() if line.startswith("controller")]
    assert len(headers) == 2
    assert "N/m" not in text and " m²" not in text and " N " not in text
    # Units("", "").kc is "" and the ISE of a dimensionless y is in s (tuning/units.py)
    assert headers[0].split()[1] == "Kc" and "ISE s" in headers[1] and "max |u|" in headers[1]
    row = next(line for line in text.splitlines() if line.startswith("PID "))
    assert row.split()[1] == "1.41"  # the configured Kc, not rounded to 1


def test_tables_of_the_suspension_say_its_units(paper, scenario1_responses):
    results = {"PID(OPT)": (paper.controllers["PID(OPT)"].gains, scenario1_responses["PID(OPT)"])}
    text = report.closed_loop_tables(paper.scenario("1"), results, units=SUSPENSION)
    assert "Kc N/m" in text and "ISE m²·s" in text and "max |u| N" in text
    assert "ss error m" in text


# ---- headings ----


def test_an_open_loop_heading_says_open_loop_once(paper):
    # scenario C's description starts with "open loop:" (configs/paper.toml)
    head = report.heading(paper.scenario("C"))
    assert head.lower().count("open loop") == 1 and head.startswith("scenario C")
    cfg = build({"scenarios": {"X": {"force": 1.0, "description": "a unit force"}}})
    assert report.heading(cfg.scenario("X")) == "scenario X (open loop): a unit force"
    assert report.heading(paper.scenario("1")).startswith("scenario 1: set-point")


# ---- figures ----


@pytest.fixture()
def figures(monkeypatch):
    """The figures `report` writes, as lists of (xlim, ylabel) of their axes."""
    seen = []
    save = report._save

    def spy(plt, fig, path):
        seen.append([(ax.get_xlim(), ax.get_ylabel(), ax) for ax in fig.axes])
        return save(plt, fig, path)

    monkeypatch.setattr(report, "_save", spy)
    return seen


def test_tmax_crops_the_time_axis(tmp_path, figures):
    sc, results = _tf_results(trajectories=True)
    report.plot_closed_loop(tmp_path, sc, [], results, units=NONE, tmax=5.0)
    (axes,) = figures
    assert len(axes) == 2  # no zoom panel when the window is given
    assert all(xlim == (0.0, 5.0) for xlim, _, _ in axes)
    assert [label for _, label, _ in axes] == ["y", "u"]  # dimensionless: no unit
    # the plotted data end at tmax too, so that the y axis fits the window
    line = axes[0][2].get_lines()[0]
    assert line.get_xdata()[-1] <= 5.0


def test_tmax_beyond_the_horizon_shows_the_horizon_and_bad_tmax_is_an_error(tmp_path, figures):
    sc, results = _tf_results(trajectories=True)
    report.plot_closed_loop(tmp_path, sc, [], results, units=NONE, tmax=1e6)
    assert figures[0][0][0] == (0.0, 30.0)
    for bad in (0.0, -1.0, math.inf, "5"):
        with pytest.raises(ConfigError, match="tmax must be a time > 0"):
            report.plot_closed_loop(tmp_path, sc, [], results, tmax=bad)


def test_open_loop_tmax(tmp_path, figures, paper):
    from tuning.simulation import simulate

    resp = simulate(paper.loop, paper.scenario("C"), trajectories=True)
    report.plot_open_loop(tmp_path, paper.scenario("C"), resp, tmax=12.5)
    (axes,) = figures
    assert len(axes) == 1 and axes[0][0] == (0.0, 12.5) and axes[0][1] == "Zs − Zus, m"


def test_without_tmax_a_zoom_shows_the_early_transient(
    tmp_path, figures, paper, scenario1_responses
):
    names = ["PID(OPT)", "IMC"]
    results = {n: (paper.controllers[n].gains, scenario1_responses[n]) for n in names}
    report.plot_closed_loop(tmp_path, paper.scenario("1"), [names], results)
    (axes,) = figures
    assert len(axes) == 4
    full, zoom = axes[0][0], axes[1][0]
    assert full == (0.0, 300.0)
    # the rule: min(2 × the shortest settling time, 3 × the longest peak time) = 2 × PID(OPT)'s
    # settling time (5.17 s; IMC peaks at 18 s). The window uses the first sample inside the
    # ±5 % band, the criterion the interpolated crossing before it: 0 <= difference < 2 dt.
    settle = float(scenario1_responses["PID(OPT)"]["settling_time"][0])
    dt = paper.scenario("1").dt
    assert zoom[0] == 0.0 and 0.0 <= zoom[1] - 2 * settle < 2 * dt


def test_a_figure_without_an_early_transient_has_no_zoom(tmp_path, figures, paper):
    # scenario B: zero force until the first switch at 5 s, so nothing moves before the first
    # input change and there is no early transient to enlarge (configs/paper.toml)
    from tuning.simulation import simulate

    resp = simulate(paper.loop, paper.scenario("B"), trajectories=True)
    report.plot_open_loop(tmp_path, paper.scenario("B"), resp)
    assert len(figures[0]) == 1 and figures[0][0][0] == (0.0, 30.0)


# ---- comparisons ----


def _record(tuner, seed, costs, objective="ise", gains=None):
    return {
        "tuner": tuner,
        "seed": seed,
        "scenario": "1",
        "objective": objective,
        "gains": gains or {"kc": 19461.0, "ti": 40.0, "td": 7.39},
        "cost": min(costs),
        "n_evals": len(costs),
        "n_penalised": 0,
        "wall_time_s": 1.0,
        "trace_cost": costs,
        "trace_time": [0.1 * (i + 1) for i in range(len(costs))],
        "info": {},
        "structure": {"derivative": "error", "filter_n": None},
    }


def test_reached_1pct_is_a_count_in_json():
    # best of any tuner 1.0: seed 0 reaches 1.005 <= 1.01, seed 1 never does (by hand)
    recs = [_record("a", 0, [2.0, 1.005, 1.0]), _record("a", 1, [3.0, 1.5])]
    doc = json.loads(json.dumps(compare.summarise(recs)))
    row = doc[0]["tuners"]["a"]
    assert row["reached_1pct"] == 1 and isinstance(row["reached_1pct"], int)
    assert row["seeds"] == 2 and isinstance(row["seeds"], int)
    assert "1/2" in report.compare_tables(compare.summarise(recs))


def test_compare_report_lists_each_config_controller_once():
    cfg = load(PAPER, ["scenarios.1.horizon=20.0"])
    sc = cfg.scenario("1")
    recs = [
        _record("de", 0, [1e-3, 9e-4], "ise"),
        _record("de", 0, [0.5, 0.4], "itae", {"kc": 20000.0, "ti": 60.0, "td": 5.0}),
        _record("ziegler-nichols", 0, [0.3], "ise", {"kc": 118273.0, "ti": 14.25, "td": 0.356}),
        _record("ziegler-nichols", 0, [30.0], "itae", {"kc": 118273.0, "ti": 14.25, "td": 0.356}),
    ]
    summary = compare.summarise(recs)
    best = {}
    for g in summary:
        best[("1", g["objective"])] = {}
        for name, r in g["tuners"].items():
            pid = cfg.controllers["PID(OPT)"].controller  # the structure of the tuned PIDs
            gains = Gains(**r["best_gains"])
            sim = ControllerSpec(f"tuned({name})", pid, gains).simulate(cfg.loop, sc)
            best[("1", g["objective"])][f"tuned({name})"] = (gains, sim)
    config = {"1": {n: (c.gains, c.simulate(cfg.loop, sc)) for n, c in cfg.controllers.items()}}
    text = report.compare_report(summary, best, config, scenarios={"1": sc})
    first = [line.split("  ")[0].strip() for line in text.splitlines()]
    for name in cfg.controllers:
        assert first.count(name) == 1, name
    # de differs per objective: two rows; the rule gives the same PID for both: one row
    assert first.count("tuned(de)") == 2 and first.count("tuned(ziegler-nichols)") == 1
    assert "ise, itae" in text
    # the summary comes first: one table per scenario × objective
    assert text.count("scenario 1, objective ise:") == 1
    assert text.count("scenario 1, objective itae:") == 1


def test_convergence_plots_the_gap_to_the_best_known_cost(tmp_path, figures):
    recs = [_record("a", 0, [4.0, 2.0, 1.5, 1.0]), _record("b", 0, [3.0, 1.2])]
    (path,) = report.plot_convergence(tmp_path, recs)
    assert path.name == "convergence-1-ise.png" and path.exists()
    (ax1, ax2) = [ax for _, _, ax in figures[0]]
    assert ax1.get_yscale() == "log" and ax2.get_yscale() == "log"
    assert ax1.get_xlabel() == "evaluations" and ax2.get_xlabel() == "wall time, s"
    assert "m²·s" in ax1.figure.texts[0].get_text()  # the ISE's unit, with the best cost
    # expected by hand: best known 1.0; relative gaps of a: 3, 1, 0.5, then 0, drawn at a third
    # of the smallest positive gap (b's 0.2). The worst is that last one: 1.2 − 1.0 cancels, so
    # the representation error of 1.2 (u · 1.2) becomes 6u relative to 0.2; with the roundings
    # of the subtraction, the divisions and of 0.2 / 3 itself, under 10u = 5 eps. 16 eps holds
    (a,) = [line for line in ax1.get_lines() if line.get_label() == "a"]
    np.testing.assert_allclose(
        a.get_ydata(), [3.0, 1.0, 0.5, 0.2 / 3], rtol=16 * np.finfo(float).eps
    )


def test_a_run_without_a_stable_candidate_yet_is_not_in_the_median():
    # two runs: the second has no best-so-far in the first column (inf); by hand, the median
    # of {1, inf} is not drawn, the median of {0.5, 2} is 1.25 (linear: exact in binary)
    lo, med, hi = report._quartiles(np.array([[1.0, 0.5], [np.inf, 2.0]]))
    assert np.isnan(med[0]) and med[1] == 1.25
    assert lo[1] == 0.875 and hi[1] == 1.625  # 0.5 + 1.5/4, 0.5 + 3 × 1.5/4


# ---- progress ----


class _Tty(io.StringIO):
    def isatty(self):
        return True


class _P:
    def __init__(self, n, best):
        self.n_evals, self.best_cost = n, best


def test_progress_bar_shows_elapsed_eta_and_best_cost():
    tty = _Tty()
    bar = ProgressBar(10, tty, min_interval=0.0)
    bar(_P(3, math.inf))  # before any finite cost
    bar(_P(4, 2.5e-3))
    bar.close()
    bar.close()  # idempotent
    out = tty.getvalue()
    assert "4/10 evals" in out and "best 0.0025" in out and "best —" in out
    assert "00:00<" in out  # elapsed<remaining, tqdm's [MM:SS<MM:SS]
    assert out.endswith("\n")
