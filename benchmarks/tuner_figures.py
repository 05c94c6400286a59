"""Each tuner on the paper's scenario 1 (ISE), 5 seeds: the figures quoted in the README.

Prints JSON (and a markdown table on stderr): per tuner, the median ISE reached, how far below
the paper's GA PID (ISE 8.4489e-4 m²·s with eq. 7's ideal derivative, this simulator), the
evaluations counted by the Problem and the wall time, on 2 worker processes.

    python benchmarks/tuner_figures.py [--seeds 5] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

import tuning

ROOT = Path(__file__).resolve().parents[1]
PAPER_GA_ISE = 8.4489e-4

# (label, tuner, options, budget): the budgets, 5,000 for GA and DE, 1,000 for bayes
RUNS = [
    ("ziegler-nichols (PID, paper's detuning)", "ziegler-nichols", None, 1),
    ("tyreus-luyben (PID, paper's detuning)", "tyreus-luyben", None, 1),
    ("random", "random", {}, 5000),
    ("ga", "ga", None, 5000),
    ("de", "de", {}, 5000),
    ("bayes (TPE + CMA-ES)", "bayes", {}, 1000),
    ("bayes (TPE only, refine = 0)", "bayes", {"refine": 0.0}, 1000),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    cfg = tuning.load(ROOT / "configs" / "paper.toml")
    rows = []
    for label, name, options, budget in RUNS:
        opts = cfg.tuning.options.get(name, {}) if options is None else options
        seeds = range(1 if budget == 1 else args.seeds)
        res = []
        for seed in seeds:
            res.append(
                tuning.tune(
                    cfg, tuner=name, options=opts, budget=budget, seed=seed, n_jobs=args.jobs
                )
            )
        costs = np.array([r.cost for r in res])
        rows.append(
            {
                "tuner": label,
                "budget": budget,
                "seeds": len(res),
                "ise_median": float(np.median(costs)),
                "ise_min": float(costs.min()),
                "ise_max": float(costs.max()),
                "below_paper_ga_pct_median": float((1 - np.median(costs) / PAPER_GA_ISE) * 100),
                "n_evals_median": float(np.median([r.n_evals for r in res])),
                "wall_time_s_median": float(np.median([r.wall_time_s for r in res])),
                "best_gains": res[int(np.argmin(costs))].gains.to_dict(),
            }
        )
        print(f"done {label}", file=sys.stderr, flush=True)
    doc = {
        "benchmark": "tuner_figures",
        "scenario": "1",
        "objective": "ise",
        "paper_ga_pid_ise": PAPER_GA_ISE,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "jobs": args.jobs},
        "tuners": rows,
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print(
        "| tuner | budget | ISE median (min–max), m²·s | below the paper's GA PID "
        "| evaluations | wall time |",
        file=sys.stderr,
    )
    print("|---|---|---|---|---|---|", file=sys.stderr)
    for r in rows:
        print(
            f"| {r['tuner']} | {r['budget']:,} | {r['ise_median']:.4e} ({r['ise_min']:.4e}–"
            f"{r['ise_max']:.4e}) | {r['below_paper_ga_pct_median']:.1f} % | "
            f"{r['n_evals_median']:,.0f} | {r['wall_time_s_median']:.1f} s |",
            file=sys.stderr,
        )


if __name__ == "__main__":
    main()
