"""Reports of simulated controllers: text tables like the paper's Tables 4–5, JSON, PNG figures."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from tuning.controllers import Gains
from tuning.problem import PENALTY
from tuning.scenario import Scenario
from tuning.simulate import CRITERIA, Response

#: JSON/report keys of a closed-loop controller, in order (see the README)
JSON_KEYS = CRITERIA


def pyplot():
    """The pyplot module on matplotlib's file-only Agg backend (no screen needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    """Lay out, write as PNG and close a figure; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _num(x: float) -> float | None:
    """A JSON-safe number: None for inf/NaN (never settles, undefined, unstable)."""
    x = float(x)
    return x if math.isfinite(x) else None


def metrics(resp: Response, i: int = 0) -> dict[str, float | None]:
    """The criteria of candidate ``i`` as a JSON-safe dict (None where inf or undefined)."""
    out: dict[str, float | None] = {k: _num(resp[k][i]) for k in JSON_KEYS}
    out["stable"] = bool(resp.stable[i])  # type: ignore[assignment]
    return out


def open_loop_metrics(resp: Response) -> dict[str, float | None]:
    """Open-loop summary: peak and final displacement, its time, the static value."""
    return {
        "peak": _num(resp["peak"][0]),
        "peak_time": _num(resp["peak_time"][0]),
        "final_value": _num(resp["final_value"][0]),
        "steady_state": _num(resp["steady_state"][0]),
    }


def gains_json(gains: Gains | None) -> dict[str, Any]:
    """Gains for JSON, or ``{}`` for a controller without PID gains (IMC)."""
    return {} if gains is None else gains.to_dict()


def _fmt(x: float | None, spec: str) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return format(x, spec)


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = "  ".join(
        h.ljust(w) if i == 0 else h.rjust(w)
        for i, (h, w) in enumerate(zip(header, widths, strict=True))
    )
    out = [line, "  ".join("-" * w for w in widths)]
    for r in rows:
        out.append(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    return "\n".join(out)


def closed_loop_tables(
    scenario: Scenario, results: dict[str, tuple[Gains | None, Response]]
) -> str:
    """Two text tables: gains and step metrics (Tables 3–4), then integrals (Table 5).

    The second table also holds the peak actuator force and whether the loop is stable.
    """
    rows1, rows2 = [], []
    for name, (gains, resp) in results.items():
        m = metrics(resp)
        g = gains
        rows1.append(
            [
                name,
                f"{g.kc:,.0f}" if g else "IMC",
                _fmt(g.ti, ".4g") if g and g.ti else "-",
                _fmt(g.td, ".4g") if g and g.td else "-",
                _fmt(m["overshoot"], ".1f"),
                _fmt(m["peak_time"], ".2f"),
                _fmt(m["rise_time"], ".2f"),
                _fmt(m["rise_time_first"], ".2f"),
                _fmt(m["settling_time"], ".2f"),
                _fmt(m["steady_state_error"], ".5f"),
            ]
        )
        rows2.append(
            [
                name,
                _fmt(m["ise"], ".5g"),
                _fmt(m["iae"], ".5g"),
                _fmt(m["itse"], ".5g"),
                _fmt(m["itae"], ".5g"),
                _fmt(m["max_force"], ",.0f"),
                "yes" if m["stable"] else "NO",
            ]
        )
    head = f"scenario {scenario.name}: {scenario.description}".rstrip(": ")
    t1 = _table(
        [
            "controller",
            "Kc",
            "τI s",
            "τD s",
            "overshoot %",
            "peak s",
            "rise 10-90 s",
            "rise to r s",
            "settling ±5% s",
            "ss error m",
        ],
        rows1,
    )
    t2 = _table(
        ["controller", "ISE m²s", "IAE m·s", "ITSE m²s²", "ITAE m·s²", "max |u| N", "stable"],
        rows2,
    )
    return f"{head}\n\n{t1}\n\n{t2}\n"


def open_loop_table(scenario: Scenario, resp: Response) -> str:
    """A one-row table for an open-loop scenario."""
    m = open_loop_metrics(resp)
    head = f"scenario {scenario.name} (open loop): {scenario.description}"
    t = _table(
        ["output", "peak m", "peak time s", "y(T) m", "static value m"],
        [
            [
                "y = Zs - Zus",
                _fmt(m["peak"], ".4f"),
                _fmt(m["peak_time"], ".2f"),
                _fmt(m["final_value"], ".4f"),
                _fmt(m["steady_state"], ".4f"),
            ]
        ],
    )
    return f"{head}\n\n{t}\n"


def plot_closed_loop(
    directory: Path,
    scenario: Scenario,
    groups: list[list[str]],
    results: dict[str, tuple[Gains | None, Response]],
) -> list[Path]:
    """PNG figures like the paper's Figures 8–13: (a) displacement, (b) actuator force.

    One figure per group of controllers; a group whose controllers were not simulated is
    skipped. Returns the files written.
    """
    plt = pyplot()

    directory.mkdir(parents=True, exist_ok=True)
    groups = [[n for n in g if n in results] for g in groups] or [list(results)]
    groups = [g for g in groups if g]
    written = []
    for gi, group in enumerate(groups, 1):
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        t = next(iter(results.values()))[1].t
        for name in group:
            resp = results[name][1]
            ax1.plot(t, resp.y[0], label=name, lw=1.2)
            ax2.plot(t, resp.u[0], label=name, lw=1.2)
        ax1.plot(t, resp.r, "k--", lw=0.8, label="set-point")
        if np.any(resp.road):
            ax1.plot(t, resp.road, color="0.6", lw=0.8, label="road Zo")
        ax1.set_ylabel("Zs − Zus, m")
        ax1.set_title(f"(a) displacement, scenario {scenario.name}")
        ax1.legend(loc="best", fontsize=8)
        ax2.set_ylabel("actuator force, N")
        ax2.set_xlabel("t, s")
        ax2.set_title("(b) actuator force")
        written.append(_save(plt, fig, directory / f"scenario-{scenario.name}-group{gi}.png"))
    return written


def plot_open_loop(directory: Path, scenario: Scenario, resp: Response) -> list[Path]:
    """A PNG like the paper's Figure 4: the displacement of the passive suspension."""
    plt = pyplot()

    directory.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(resp.t, resp.y[0], label="Zs − Zus")
    if np.any(resp.road):
        ax.plot(resp.t, resp.road, color="0.6", lw=0.8, label="road Zo")
    ax.set_xlabel("t, s")
    ax.set_ylabel("m")
    ax.set_title(f"scenario {scenario.name} (open loop): {scenario.description}", fontsize=9)
    ax.legend()
    return [_save(plt, fig, directory / f"scenario-{scenario.name}.png")]


def compare_tables(summary: list[dict[str, Any]]) -> str:
    """One text table per scenario × objective of a comparison (see `tuning.compare`)."""
    out = []
    for g in summary:
        rows = []
        for name, r in g["tuners"].items():
            gains = r["best_gains"]
            rows.append(
                [
                    name,
                    str(r["seeds"]),
                    _fmt(r["cost_median"], ".5g"),
                    f"{_fmt(r['cost_q25'], '.4g')}–{_fmt(r['cost_q75'], '.4g')}",
                    f"{gains['kc']:,.0f}",
                    _fmt(gains["ti"], ".4g") if gains["ti"] else "-",
                    _fmt(gains["td"], ".4g") if gains["td"] else "-",
                    r["reached_1pct"],
                    _fmt(r["evals_to_1pct_median"], ",.0f"),
                    _fmt(r["time_to_1pct_s_median"], ".2f"),
                    _fmt(r["n_evals_median"], ",.0f"),
                    _fmt(r["wall_time_s_median"], ".2f"),
                ]
            )
        head = (
            f"scenario {g['scenario']}, objective {g['objective']}: best cost of any tuner "
            f"{_fmt(g['best_cost'], '.6g')}"
        )
        table = _table(
            [
                "tuner",
                "seeds",
                "cost median",
                "IQR",
                "best Kc",
                "τI s",
                "τD s",
                "≤1% seeds",
                "evals to 1%",
                "s to 1%",
                "evals",
                "wall s",
            ],
            rows,
        )
        out.append(f"{head}\n\n{table}\n")
    return "\n".join(out)


def _unpenalised(x: np.ndarray) -> np.ndarray:
    """NaN where a value is the penalty of unstable candidates (kept off the plots' scale)."""
    return np.where(x >= PENALTY, np.nan, x)


def plot_convergence(directory: Path, records: list[dict[str, Any]]) -> list[Path]:
    """Best cost so far against evaluations and against wall time, median and IQR over seeds."""
    plt = pyplot()

    from tuning.compare import running_min

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    keys = dict.fromkeys((r["scenario"], r["objective"]) for r in records)
    for sc, obj in keys:
        recs = [r for r in records if r["scenario"] == sc and r["objective"] == obj]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
        for k, tuner in enumerate(dict.fromkeys(r["tuner"] for r in recs)):
            color = f"C{k % 10}"
            rs = [r for r in recs if r["tuner"] == tuner]
            n = max(len(r["trace_cost"]) for r in rs)
            if n == 1:  # a rule: one evaluation, drawn as a level
                c = rs[0]["trace_cost"][0]
                if c is not None and c < PENALTY:
                    ax1.axhline(c, ls="--", lw=1.0, color=color, label=f"{tuner} (1 evaluation)")
                    ax2.axhline(c, ls="--", lw=1.0, color=color)
                continue
            mins = np.full((len(rs), n), np.nan)
            for i, r in enumerate(rs):
                rm = _unpenalised(running_min(r["trace_cost"]))
                mins[i, : rm.size] = rm
                mins[i, rm.size :] = rm[-1] if rm.size else np.nan
            x = np.arange(1, n + 1)
            med = np.nanmedian(mins, axis=0)
            ax1.plot(x, med, label=tuner, lw=1.3, drawstyle="steps-post", color=color)
            if len(rs) > 1:
                lo, hi = np.nanpercentile(mins, [25, 75], axis=0)
                ax1.fill_between(x, lo, hi, color=color, alpha=0.2, step="post")
            tmax = max((r["trace_time"][-1] for r in rs if r["trace_time"]), default=1.0)
            grid = np.linspace(0, tmax, 200)
            on_grid = np.full((len(rs), grid.size), np.nan)
            for i, r in enumerate(rs):
                rm = _unpenalised(running_min(r["trace_cost"]))
                t = np.asarray(r["trace_time"], dtype=float)
                if rm.size:
                    idx = np.searchsorted(t, grid, side="right") - 1
                    on_grid[i] = np.where(idx >= 0, rm[np.clip(idx, 0, None)], np.nan)
            with warnings.catch_warnings():  # before a run's first evaluation: all NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                ax2.plot(grid, np.nanmedian(on_grid, axis=0), color=color, lw=1.3)
                if len(rs) > 1:
                    lo, hi = np.nanpercentile(on_grid, [25, 75], axis=0)
                    ax2.fill_between(grid, lo, hi, color=color, alpha=0.2)
        for ax, xl in ((ax1, "evaluations"), (ax2, "wall time, s")):
            ax.set_yscale("log")
            ax.set_xlabel(xl)
            ax.set_ylabel(f"best {obj} so far")
            ax.grid(alpha=0.3)
        ax1.legend(fontsize=8)
        fig.suptitle(f"scenario {sc}, objective {obj}: median and interquartile range over seeds")
        written.append(_save(plt, fig, directory / f"convergence-{sc}-{obj}.png"))
    return written
