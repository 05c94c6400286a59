"""What persistence costs a ``bayes`` run: in memory, with a run directory, with a SQLite study.

The same run (the paper's scenario 1, ISE, 200 trials, batch 8, seed 0, 1 worker) three ways,
each repeated, in one process after one warm-up run (kernels compiled):

- ``memory``: `tuning.tune` without a directory, the baseline;
- ``out``: with ``out=DIR`` (the default of ``tuning tune --out``): ``run.json``, one fsynced
  line of ``history.jsonl`` per batch, ``result.json``;
- ``sqlite``: with ``options={"storage": "sqlite:///DIR/study.db"}`` as well, Optuna's RDB
  storage (what ``--out`` used before; now only when the user asks for a storage).

Prints JSON with the median wall time of each and its ratio to ``memory``; writes it to
``benchmarks/results/bayes_persistence.json``.

    python benchmarks/bayes_persistence.py [--repeats 3] [--budget 200]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

import tuning

ROOT = Path(__file__).resolve().parents[1]


def once(cfg, budget: int, mode: str) -> tuple[float, float]:
    """Wall time (s) and cost of one run in ``mode``."""
    with tempfile.TemporaryDirectory() as d:
        options = {"batch": 8}
        out = None
        if mode in ("out", "sqlite"):
            out = Path(d) / "run"
        if mode == "sqlite":
            options["storage"] = f"sqlite:///{Path(d) / 'study.db'}"
        t0 = time.perf_counter()
        r = tuning.tune(
            cfg, tuner="bayes", budget=budget, seed=0, n_jobs=1, options=options, out=out
        )
        return time.perf_counter() - t0, r.cost


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--budget", type=int, default=200)
    args = ap.parse_args()
    cfg = tuning.load(ROOT / "configs" / "paper.toml")
    once(cfg, 16, "memory")  # compile the kernels, import optuna
    modes = ("memory", "out", "sqlite")
    times: dict[str, list[float]] = {m: [] for m in modes}
    costs: dict[str, float] = {}
    for _ in range(args.repeats):
        for m in modes:  # interleaved, so that a slow phase of the machine hits all three
            t, c = once(cfg, args.budget, m)
            times[m].append(t)
            costs[m] = c
    base = float(np.median(times["memory"]))
    doc = {
        "benchmark": "bayes_persistence",
        "budget": args.budget,
        "repeats": args.repeats,
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "modes": {
            m: {
                "wall_s_median": float(np.median(times[m])),
                "wall_s_all": times[m],
                "ratio_to_memory": float(np.median(times[m])) / base,
                "cost": costs[m],
            }
            for m in modes
        },
    }
    text = json.dumps(doc, indent=2)
    print(text)
    (ROOT / "benchmarks" / "results" / "bayes_persistence.json").write_text(text + "\n")


if __name__ == "__main__":
    main()
