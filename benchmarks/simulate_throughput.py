"""Throughput of the batched simulator on scenario 1 (300 s at dt = 0.01 s, all criteria).

Prints one JSON document: candidates per second for S = 1, 64, 1024, 10 000 with 1 and 2
workers; two baselines timed in the same run, the per-candidate python-control loop
(``feedback`` + ``forced_response``) and a pure-NumPy batched stepper (what the compiled
kernel replaces); the speed-up of 2 workers over 1; and the peak resident memory of a fresh
process scoring S = 10 000 on the fast path.

    python benchmarks/simulate_throughput.py [--quick] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tuning.controllers import PID
from tuning.loop import Loop
from tuning.plant import QuarterCar
from tuning.scenario import Scenario
from tuning.signals import constant
from tuning.simulation import batches, discretise, simulate

LOOP = Loop(QuarterCar().linear_plant(), 10.0, 30.0)
SC1 = Scenario("1", 300.0, 0.01, setpoint=constant(0.05))


def candidates(S: int, seed: int = 0) -> np.ndarray:
    """S random PIDs around the paper's gains (Kc log-uniform 1e3..1e5, N/m)."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [10 ** rng.uniform(3, 5, S), rng.uniform(5, 100, S), rng.uniform(0.1, 10, S)]
    )


def best_rate(fn, S: int, repeats: int) -> float:
    """Candidates per second, best of ``repeats`` timed calls."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return S / best


def python_control_rate(n: int = 5) -> float:
    """The per-candidate python-control loop: build, feedback, forced_response, criteria."""
    import control as ct

    car = QuarterCar()
    s = ct.tf("s")
    gp = ct.tf(car.gp().num, car.gp().den)
    gv, gm = ct.tf([1], [10, 1]), ct.tf([1], [30, 1])
    t = SC1.time()
    r = 0.05 + 0 * t
    K = candidates(n, seed=1)
    t0 = time.perf_counter()
    for kc, ti, td in K:
        c = kc * (1 + 1 / (ti * s) + td * s)
        y = ct.forced_response(ct.feedback(gv * c * gp, gm), t, r).outputs
        e = r - y
        np.trapezoid(e**2, t), np.trapezoid(np.abs(e), t), np.max(y)
    return n / (time.perf_counter() - t0)


def numpy_rate(S: int = 256) -> float:
    """A pure-NumPy batched stepper (einsum per step) with the same discretisation."""
    K = candidates(S, seed=2)
    t0 = time.perf_counter()
    ((_, batch),) = batches(LOOP, PID(), K)
    phi, gam = discretise(batch, SC1.dt)
    # the set-point and road columns of the inputs (r, road, load, noise)
    g = gam[..., :2] @ np.array([0.05, 0.0])
    x = np.zeros((S, phi.shape[1]))
    ise = np.zeros(S)
    for _ in range(SC1.n_steps):
        y = np.einsum("sn,sn->s", batch.Cy, x)
        ise += (0.05 - y) ** 2
        x = np.einsum("sij,sj->si", phi, x) + g
    return S / (time.perf_counter() - t0)


def peak_memory_mb(S: int) -> float:
    """Peak RSS (MB) of a fresh process that scores S candidates on the fast path."""
    here = str(Path(__file__).parent)
    code = (
        f"import resource, sys; sys.path.insert(0, {here!r});"
        "from simulate_throughput import candidates, LOOP, SC1;"
        "from tuning.simulation import simulate; from tuning.controllers import PID;"
        f"simulate(LOOP, SC1, PID(), candidates({S}));"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="S up to 1024, one repeat")
    ap.add_argument("--out", type=Path, help="also write the JSON here")
    args = ap.parse_args()
    sizes = [1, 64, 1024] if args.quick else [1, 64, 1024, 10_000]
    # warm-up: compile the kernels here and in the workers
    simulate(LOOP, SC1, PID(), candidates(1))
    simulate(LOOP, SC1, PID(), candidates(2))
    simulate(LOOP, SC1, PID(), candidates(64))
    simulate(LOOP, SC1, PID(), candidates(1024), n_jobs=2)
    rates: dict[str, dict[str, float]] = {"1": {}, "2": {}}
    for S in sizes:
        K = candidates(S)
        reps = {1: 30, 64: 10, 1024: 5}.get(S, 3)
        for jobs in (1, 2):
            rates[str(jobs)][str(S)] = best_rate(
                lambda K=K, jobs=jobs: simulate(LOOP, SC1, PID(), K, n_jobs=jobs), S, reps
            )
    pc = python_control_rate()
    npr = numpy_rate()
    doc = {
        "benchmark": "simulate_throughput",
        "scenario": "1 (300 s, dt = 0.01 s, 30 001 samples, all criteria)",
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
        },
        "candidates_per_s": rates,
        "baselines_candidates_per_s": {"python_control_loop": pc, "numpy_batched_S256": npr},
        "speedup_over_python_control": {
            jobs: {S: v / pc for S, v in r.items()} for jobs, r in rates.items()
        },
        "speedup_2_over_1_workers": {
            S: rates["2"][S] / rates["1"][S] for S in rates["1"] if int(S) >= 1024
        },
        "peak_rss_mb": {str(sizes[-1]): peak_memory_mb(sizes[-1])},
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
