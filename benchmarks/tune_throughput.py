"""Throughput of a whole tuning run against the per-candidate python-control loop (issue 10).

Runs, each as the installed command line in a subprocess (a fresh process, its own worker
processes, exactly as a user runs it)::

    tuning tune configs/paper.toml --tuner random --objective iae --budget 20000 --jobs J --json

for J = 2 and 1 on the linear path, and the same with ``--set actuator.limits=[-L, L]`` (the
sampled-data path: digital PID, saturation) for J = 2 and 1: the four runs make a round, and
the rounds are repeated (``--repeat``, 3), so that the figures are the medians of runs
interleaved with one another (on this VM one run of the same command differs from the next by
up to 20 %, and a ratio of two single runs by more). The command runs the package of this
working tree (``PYTHONPATH`` set to it: an installed copy may be older). The rate of a run is
its own ``n_evals / wall_time_s`` from the JSON it prints (the tuner's run, worker start-up
and the kernels' first load included, the interpreter's start-up and config loading not);
``process_s`` is the whole command's wall time and ``cpu_s`` the processor time of the
command and its workers (so ``cpu_s / process_s`` is how many cores it kept busy on average).
The baseline is timed in the same run, in slices before, between and after the rounds, so
that a change of the machine's speed meanwhile shows: python-control's ``feedback`` +
``forced_response`` for one candidate at a time on the same scenario (scenario 1: 300 s at
0.01 s, 30,001 samples) and the IAE of its error, candidates drawn as the random tuner draws
them (the same bounds). The figures are the median rates of each kind of run over the rounds,
over the baseline's rate; ``per_round`` gives each round's speed-ups, their spread.
How much of the machine other processes used just before is sampled from ``/proc/stat``
(quiet: less than a quarter of a core).

    python benchmarks/tune_throughput.py [--budget N] [--baseline N] [--limit L] [--repeat R]
                                         [--out FILE]

Prints one JSON document and writes it to ``benchmarks/results/tune_throughput.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this working tree's package, here and in the commands
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
CONFIG = ROOT / "configs" / "paper.toml"
RESULT = ROOT / "benchmarks" / "results" / "tune_throughput.json"

#: the goals of issue 10, as ratios to the python-control loop and of 2 workers to 1
GOALS = {"linear_x_python_control": 1000.0, "sampled_x_python_control": 500.0, "speedup_2_1": 1.7}

#: the runs of a round, in order: the linear path on 2 and 1 processes, then the sampled
KINDS = ("linear_jobs2", "linear_jobs1", "sampled_jobs2", "sampled_jobs1")


def busy_cores(seconds: float = 1.0) -> float:
    """Cores kept busy by all processes over ``seconds`` (from /proc/stat; nan elsewhere)."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat", encoding="ascii") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
        idle = fields[3] + fields[4]  # idle, iowait
        return sum(fields[:8]) - idle, sum(fields[:8])

    try:
        b0, t0 = sample()
        time.sleep(seconds)
        b1, t1 = sample()
    except OSError:
        return float("nan")
    return (b1 - b0) / max(t1 - t0, 1) * (os.cpu_count() or 1)


def candidates(n: int, seed: int) -> np.ndarray:
    """``n`` gains drawn as the random tuner draws them, in the default bounds of the config."""
    from tuning.config import load
    from tuning.run import bounds_for

    cfg = load(CONFIG)
    bounds = bounds_for(cfg.loop, cfg.tuning.bounds)
    return bounds.from_unit(np.random.default_rng(seed).random((n, 3)))


def python_control_seconds(K: np.ndarray) -> float:
    """Wall time of the per-candidate python-control loop over the gains ``K``, s.

    Per candidate: the PID ``kc (1 + 1/(ti s) + td s)`` on the error, in series with the
    actuator ``1/(10 s + 1)`` and the plant, the sensor ``1/(30 s + 1)`` in the feedback
    (``control.feedback``), its response to the 0.05 m set-point step over 300 s at 0.01 s
    (``control.forced_response``) and the IAE of the error (trapezoid rule).
    """
    import control as ct

    from tuning.plant import QuarterCar

    gp = QuarterCar().gp()
    plant = ct.tf(gp.num, gp.den)
    s = ct.tf("s")
    gv, gm = ct.tf([1.0], [10.0, 1.0]), ct.tf([1.0], [30.0, 1.0])
    t = np.linspace(0.0, 300.0, 30_001)
    r = np.full_like(t, 0.05)
    t0 = time.perf_counter()
    for kc, ti, td in K:
        c = kc * (1 + 1 / (ti * s) + td * s)
        y = ct.forced_response(ct.feedback(gv * c * plant, gm), t, r).outputs
        np.trapezoid(np.abs(r - y), t)
    return time.perf_counter() - t0


def tune(budget: int, jobs: int, limit: float | None) -> dict[str, object]:
    """One ``tuning tune ... --json`` in a subprocess: its n_evals, wall time and rate."""
    argv = ["tuning", "tune", str(CONFIG), "--tuner", "random", "--objective", "iae"]
    argv += ["--budget", str(budget), "--jobs", str(jobs), "--json"]
    if limit is not None:
        argv += ["--set", f"actuator.limits=[{-limit!r},{limit!r}]"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, check=False, cwd=ROOT, env=ENV)
    process_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()}")
    doc = json.loads(done.stdout)
    return {
        "command": " ".join(argv[:2] + ["configs/paper.toml"] + argv[3:]),
        "n_evals": doc["n_evals"],
        "n_penalised": doc["n_penalised"],
        "wall_time_s": doc["wall_time_s"],
        "process_s": process_s,
        "cpu_s": cpu_s,
        "candidates_per_s": doc["n_evals"] / doc["wall_time_s"],
        "cost": doc["cost"],
    }


def saturated_share(limit: float, n: int = 512) -> float:
    """Share of the stable random candidates whose command the limits cut.

    On the linear path (no limits) the actuator force is the command through the lag
    ``1/(10 s + 1)``, whose step response does not overshoot: a force beyond the limit means a
    command beyond it, so this share is a lower bound of the candidates the limits change.
    """
    from tuning.config import load
    from tuning.simulation import simulate

    cfg = load(CONFIG)
    resp = simulate(cfg.loop, cfg.scenario("1"), cfg.tuning.structure, candidates(n, seed=7))
    force = resp["max_force"][resp.stable]
    return float(np.mean(force > limit)) if force.size else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=20_000, help="evaluations per tuning run")
    ap.add_argument("--baseline", type=int, default=24, help="python-control candidates")
    ap.add_argument("--limit", type=float, default=5000.0, help="actuator limit, N")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of the four runs")
    ap.add_argument("--out", type=Path, default=RESULT, help="where to write the JSON")
    args = ap.parse_args()
    if args.repeat < 1 or args.baseline < args.repeat + 1:
        ap.error("--repeat must be >= 1 and --baseline >= repeat + 1 (a baseline slice each)")
    busy = busy_cores()
    load_before = os.getloadavg()
    # warm-up: compile (or load) every kernel variant the runs need, and the baseline's imports
    tune(512, 2, None)
    tune(512, 2, args.limit)
    K = candidates(args.baseline, seed=1)
    warnings.filterwarnings("ignore", category=RuntimeWarning)  # unstable candidates overflow
    python_control_seconds(K[:1])
    slices = np.array_split(np.arange(args.baseline), args.repeat + 1)
    pc_s = [python_control_seconds(K[slices[0]])]
    runs: dict[str, list[dict[str, object]]] = {k: [] for k in KINDS}
    for r in range(args.repeat):  # rounds: the four runs, then a slice of the baseline
        for kind in KINDS:
            jobs = 2 if kind.endswith("2") else 1
            runs[kind].append(tune(args.budget, jobs, args.limit if "sampled" in kind else None))
        pc_s.append(python_control_seconds(K[slices[r + 1]]))
    pc_rates = [len(sl) / s for sl, s in zip(slices, pc_s, strict=True)]
    pc = args.baseline / sum(pc_s)
    # the figures from the median rate of each kind of run over the rounds
    rate = {k: float(np.median([v["candidates_per_s"] for v in runs[k]])) for k in KINDS}
    figures = {
        "linear_x_python_control": rate["linear_jobs2"] / pc,
        "sampled_x_python_control": rate["sampled_jobs2"] / pc,
        "speedup_2_1": rate["linear_jobs2"] / rate["linear_jobs1"],
        "sampled_speedup_2_1": rate["sampled_jobs2"] / rate["sampled_jobs1"],
        "linear_jobs1_x_python_control": rate["linear_jobs1"] / pc,
        "sampled_jobs1_x_python_control": rate["sampled_jobs1"] / pc,
    }

    def each(a: str, b: str) -> list[float]:  # a ratio in each round (its spread)
        pairs = zip(runs[a], runs[b], strict=True)
        return [x["candidates_per_s"] / y["candidates_per_s"] for x, y in pairs]

    per_round = {
        "speedup_2_1": each("linear_jobs2", "linear_jobs1"),
        "sampled_speedup_2_1": each("sampled_jobs2", "sampled_jobs1"),
    }
    doc = {
        "benchmark": "tune_throughput",
        "budget": args.budget,
        "how": "the tuning runs are the `tuning` command in a subprocess; rate = n_evals / "
        "wall_time_s of its --json; baseline: python-control feedback + forced_response, one "
        "candidate at a time, scenario 1 (30,001 samples), timed in slices between the "
        "rounds; figures from the median rate of each kind of run",
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
        },
        "phase": {
            "busy_cores_before": busy,
            "quiet": bool(busy < 0.25),
            "loadavg_before": load_before,
            "loadavg_after": os.getloadavg(),
        },
        "baseline_python_control": {
            "candidates": args.baseline,
            "candidates_per_s": pc,
            "per_slice_candidates_per_s": pc_rates,
        },
        "actuator_limit_N": args.limit,
        "limit_binds_share_of_stable": saturated_share(args.limit),
        "rounds": args.repeat,
        "runs": runs,
        "figures": figures,
        "per_round": per_round,
        "goals": GOALS,
        "met": {k: bool(figures[k] >= v) for k, v in GOALS.items()},
    }
    text = json.dumps(doc, indent=2)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")


if __name__ == "__main__":
    sys.exit(main())
