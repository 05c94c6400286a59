"""Speed of the linear kernel `tuning._step.step_batch` against its previous version.

The baseline is the kernel as it was before issue 10's reshape (two input columns, twelve
criteria rows, crossings and settling recorded with selects at every step, state update
with the lanes loop inside the rows loop), kept below as ``old_step_batch`` and compiled
in the same run. Both step the same random stable 7-state loops (the size of the paper's
closed loop) over scenario 1's 30,001 samples (300 s at 0.01 s), 16 lanes per block, one
core; each is timed ``--repeats`` times interleaved with the other and the best is kept.
Prints one JSON document: candidates/s and ns per candidate-step of each, their ratio, and
the largest relative difference of the twelve criteria both compute (the new kernel must
agree to rounding); the new kernel in blocks of `tuning._kernel.WIDE` lanes (``wide``, what
`tuning._kernel.spans` uses for batches that large) against 16, and whether its numbers are
the same; the modal variant (``modal``: the same loops in their modal form, `modal_of`,
what `tuning.modal` gives a loop) against ``wide``, and the largest relative difference of
their criteria (rounding, amplified by the condition of the modal transformation); and the
cost of a real Schur form per candidate (`schur_cost`) beside the kernel's time per
candidate.

    python benchmarks/kernel_speed.py [--candidates 256] [--repeats 9] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
from numba import njit

from tuning import _kernel

N = 7  # states of the paper's closed loop
B = 16  # lanes

# rows and accumulators of the old kernel
ISE, IAE, ITSE, ITAE, ZMAX, TPEAK, T10, T90, T100, TSETTLE, UMAX, YFINAL = range(12)
A_ISE, A_IAE, A_ITSE, A_ITAE, A_ZMAX, A_KPEAK, A_UMAX, A_KOUT, A_DEVOUT, A_DEVIN = range(10)
A_HIT, A_K, A_ZA, A_ZB = 10, 13, 16, 19
N_ACC = 22


# the baseline: the kernel of tuning/_step.py before issue 10 (N = 7, B = 16)
@njit(nogil=True, fastmath={"contract"}, error_model="numpy")
def old_step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, out, y_traj, u_traj):
    S = phi.shape[2]
    K1 = w.shape[0]
    store = y_traj.shape[0] > 0
    half = 0.5 * dt
    inf = np.inf
    pb = np.zeros((N, N, B))
    gb = np.zeros((N, 2, B))
    cyb = np.zeros((N, B))
    cub = np.zeros((N, B))
    dyb = np.zeros((2, B))
    dub = np.zeros((2, B))
    x = np.zeros((N, B))
    xn = np.zeros((N, B))
    yk = np.zeros(B)
    uk = np.zeros(B)
    yprev = np.zeros(B)
    zprev = np.zeros(B)
    # per-lane accumulators; crossings are recorded branch-free and interpolated at the end
    acc = np.zeros((N_ACC, B))
    inv = 1.0 / norm
    thresholds = (0.1, 0.9, 1.0)
    for b0 in range(0, S, B):
        nb = min(B, S - b0)
        # copy the block (zero-padded) so that every inner loop has B iterations
        pb[:] = 0.0
        gb[:] = 0.0
        cyb[:] = 0.0
        cub[:] = 0.0
        dyb[:] = 0.0
        dub[:] = 0.0
        for s in range(nb):
            c = b0 + s
            for i in range(N):
                for j in range(N):
                    pb[i, j, s] = phi[i, j, c]
                gb[i, 0, s] = gam[i, 0, c]
                gb[i, 1, s] = gam[i, 1, c]
                cyb[i, s] = cy[i, c]
                cub[i, s] = cu[i, c]
            for j in range(2):
                dyb[j, s] = dy[j, c]
                dub[j, s] = du[j, c]
        x[:] = 0.0
        acc[:] = 0.0
        for k in range(K1):
            w0 = w[k, 0]
            w1 = w[k, 1]
            tk = k * dt
            fk = float(k)
            for s in range(B):
                ya = dyb[0, s] * w0 + dyb[1, s] * w1
                ua = dub[0, s] * w0 + dub[1, s] * w1
                for i in range(N):
                    ya += cyb[i, s] * x[i, s]
                    ua += cub[i, s] * x[i, s]
                yk[s] = ya
                uk[s] = ua
            if store:
                for s in range(nb):
                    y_traj[b0 + s, k] = yk[s]
                    u_traj[b0 + s, k] = uk[s]
            if k == 0:
                for s in range(B):
                    z = yk[s] * inv
                    acc[A_UMAX, s] = abs(uk[s])
                    acc[A_ZMAX, s] = z
                    for q in range(3):
                        hit = z >= thresholds[q]
                        acc[A_HIT + q, s] = 1.0 if hit else 0.0
                        acc[A_K + q, s] = 0.0
                    dev = abs(z - 1.0)
                    acc[A_KOUT, s] = 0.0 if dev > band else -1.0
                    acc[A_DEVOUT, s] = dev
                    yprev[s] = yk[s]
                    zprev[s] = z
            else:
                rl = r[k - 1]  # the set-point held over [t_{k-1}, t_k]
                t0 = tk - dt
                for s in range(B):
                    y = yk[s]
                    z = y * inv
                    ea = rl - yprev[s]
                    eb = rl - y
                    ea2 = ea * ea
                    eb2 = eb * eb
                    aa = abs(ea)
                    ab = abs(eb)
                    acc[A_ISE, s] += half * (ea2 + eb2)
                    acc[A_IAE, s] += half * (aa + ab)
                    acc[A_ITSE, s] += half * (t0 * ea2 + tk * eb2)
                    acc[A_ITAE, s] += half * (t0 * aa + tk * ab)
                    acc[A_UMAX, s] = max(acc[A_UMAX, s], abs(uk[s]))
                    better = z > acc[A_ZMAX, s]
                    acc[A_ZMAX, s] = z if better else acc[A_ZMAX, s]
                    acc[A_KPEAK, s] = fk if better else acc[A_KPEAK, s]
                    zp = zprev[s]
                    for q in range(3):
                        hit = (acc[A_HIT + q, s] == 0.0) and (z >= thresholds[q])
                        acc[A_HIT + q, s] = 1.0 if hit else acc[A_HIT + q, s]
                        acc[A_K + q, s] = fk if hit else acc[A_K + q, s]
                        acc[A_ZA + q, s] = zp if hit else acc[A_ZA + q, s]
                        acc[A_ZB + q, s] = z if hit else acc[A_ZB + q, s]
                    dev = abs(z - 1.0)
                    out_ = dev > band
                    entering = (not out_) and (abs(zp - 1.0) > band)
                    acc[A_KOUT, s] = fk if out_ else acc[A_KOUT, s]
                    acc[A_DEVOUT, s] = dev if out_ else acc[A_DEVOUT, s]
                    acc[A_DEVIN, s] = dev if entering else acc[A_DEVIN, s]
                    yprev[s] = y
                    zprev[s] = z
            if k == K1 - 1:
                break
            for i in range(N):
                for s in range(B):
                    a = gb[i, 0, s] * w0 + gb[i, 1, s] * w1
                    for j in range(N):
                        a += pb[i, j, s] * x[j, s]
                    xn[i, s] = a
            for i in range(N):
                for s in range(B):
                    x[i, s] = xn[i, s]
        last = float(K1 - 1)
        for s in range(nb):
            c = b0 + s
            out[ISE, c] = acc[A_ISE, s]
            out[IAE, c] = acc[A_IAE, s]
            out[ITSE, c] = acc[A_ITSE, s]
            out[ITAE, c] = acc[A_ITAE, s]
            out[ZMAX, c] = acc[A_ZMAX, s]
            out[TPEAK, c] = acc[A_KPEAK, s] * dt
            out[UMAX, c] = acc[A_UMAX, s]
            out[YFINAL, c] = yprev[s]
            for q in range(3):
                kq = acc[A_K + q, s]
                if acc[A_HIT + q, s] == 0.0:
                    tq = inf
                elif kq == 0.0:
                    tq = 0.0
                else:
                    za = acc[A_ZA + q, s]
                    zb = acc[A_ZB + q, s]
                    tq = (kq - 1.0 + (thresholds[q] - za) / (zb - za)) * dt
                out[T10 + q, c] = tq
            kout = acc[A_KOUT, s]
            if kout < 0.0:
                out[TSETTLE, c] = 0.0
            elif kout == last:
                out[TSETTLE, c] = inf
            else:
                do = acc[A_DEVOUT, s]
                out[TSETTLE, c] = (kout + (do - band) / (do - acc[A_DEVIN, s])) * dt


def systems(S: int, K1: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """S random stable discrete loops of N states (eigenvalues 0.9..0.9999) and a unit step."""
    rng = np.random.default_rng(seed)
    phi = np.empty((N, N, S))
    for s in range(S):
        V = np.eye(N) + 0.3 * rng.standard_normal((N, N))
        phi[:, :, s] = V @ np.diag(rng.uniform(0.9, 0.9999, N)) @ np.linalg.inv(V)
    gam = 0.01 * rng.standard_normal((N, 2, S))
    cy, cu = rng.standard_normal((N, S)), rng.standard_normal((N, S))
    dy, du = np.zeros((2, S)), rng.standard_normal((2, S))
    w = np.zeros((K1, 2))
    w[:, 0] = 1.0
    w.flags.writeable = False
    r = np.full(K1, 0.05)
    r.flags.writeable = False
    return phi, gam, cy, dy, cu, du, w, r


def modal_of(phi: np.ndarray, gam: np.ndarray, cy: np.ndarray, cu: np.ndarray) -> tuple:
    """The modal form of the random loops of `systems` for the kernel's modal variant.

    Their eigenvalues are real: Φ_J is diagonal, given as the entries of N // 2 diagonal
    2 × 2 blocks and a 1 × 1 block (the layout of `tuning.modal`), ``Γ_J = V⁻¹ Γ`` and the
    output rows ``C V``.
    """
    S = phi.shape[2]
    nc = 4 * (N // 2) + N % 2
    coef, gz = np.zeros((nc, 1, S)), np.empty_like(gam)
    cyz, cuz = np.empty_like(cy), np.empty_like(cu)
    for s in range(S):
        lam, V = np.linalg.eig(phi[:, :, s])
        lam, V = lam.real, V.real
        for b in range(N // 2):
            coef[4 * b, 0, s], coef[4 * b + 3, 0, s] = lam[2 * b], lam[2 * b + 1]
        if N % 2:
            coef[-1, 0, s] = lam[-1]
        gz[:, :, s] = np.linalg.solve(V, gam[:, :, s])
        cyz[:, s], cuz[:, s] = cy[:, s] @ V, cu[:, s] @ V
    return coef, gz, cyz, cuz


def schur_cost(phi: np.ndarray, repeats: int) -> dict[str, float]:
    """What a real Schur form per candidate would cost and could save (issue 10's question).

    ``Φ = Q T Qᵀ`` with T quasi-upper-triangular would let the kernel skip T's structural
    zeros: N(N+1)/2 entries and the N − 1 of the subdiagonal (2×2 blocks) instead of N².
    Timed here: `scipy.linalg.schur` per candidate (it has no batch form), best of
    ``repeats``.
    """
    from scipy.linalg import schur

    S = phi.shape[2]
    mats = [np.ascontiguousarray(phi[:, :, s]) for s in range(S)]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for m in mats:
            schur(m, output="real")
        best = min(best, time.perf_counter() - t0)
    return {
        "schur_us_per_candidate": best / S * 1e6,
        "dense_entries": N * N,
        "quasi_triangular_entries": N * (N + 1) // 2 + N - 1,
    }


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative difference of the finite entries of ``a`` and ``b``."""
    fin = np.isfinite(b) & np.isfinite(a)
    d = np.abs(a[fin] - b[fin]) / np.maximum(np.abs(b[fin]), 1e-300)
    return float(d.max()) if d.size else 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    S, K1 = args.candidates, 30_001
    phi, gam, cy, dy, cu, du, w, r = systems(S, K1)
    e = np.empty((0, 0))
    new = _kernel.kernel(N, B, 2)
    wide = _kernel.kernel(N, _kernel.WIDE, 2)
    out_old = np.empty((12, S))
    out_new = np.empty((_kernel.N_OUT, S))
    out_wide = np.empty((_kernel.N_OUT, S))

    def run_old() -> None:
        old_step_batch(phi, gam, cy, dy, cu, du, w, r, 0.01, 0.05, 0.05, out_old, e, e)

    def run_new() -> None:
        new(phi, gam, cy, dy, cu, du, w, r, 0.01, 0.05, 0.05, np.int64(K1), out_new, e, e)

    def run_wide() -> None:
        wide(phi, gam, cy, dy, cu, du, w, r, 0.01, 0.05, 0.05, np.int64(K1), out_wide, e, e)

    modal = _kernel.kernel(N, _kernel.WIDE, 2, modal=True)
    coef, gz, cyz, cuz = modal_of(phi, gam, cy, cu)
    out_modal = np.empty((_kernel.N_OUT, S))

    def run_modal() -> None:
        modal(coef, gz, cyz, dy, cuz, du, w, r, 0.01, 0.05, 0.05, np.int64(K1), out_modal, e, e)

    runs = (("old", run_old), ("new", run_new), ("wide", run_wide), ("modal", run_modal))
    best = {name: np.inf for name, _ in runs}
    for _, fn in runs:  # compile / load
        fn()
    for _ in range(args.repeats):
        for name, fn in runs:
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    fin = np.isfinite(out_old)
    same = bool(np.array_equal(fin, np.isfinite(out_new[:12])))
    diff = np.abs(out_new[:12][fin] - out_old[fin]) / np.maximum(np.abs(out_old[fin]), 1e-300)
    result = {
        "benchmark": "kernel_speed",
        "machine": platform.processor() or platform.machine(),
        "states": N,
        "lanes": B,
        "candidates": S,
        "samples": K1,
        "repeats": args.repeats,
        **{f"{k}_candidates_per_s": S / best[k] for k in best},
        **{f"{k}_ns_per_candidate_step": best[k] / (S * K1) * 1e9 for k in best},
        "speedup_new_over_old": best["old"] / best["new"],
        "wide_lanes": _kernel.WIDE,
        "speedup_wide_over_new": best["new"] / best["wide"],
        "wide_same_as_new": bool(np.array_equal(out_wide, out_new)),
        "speedup_modal_over_wide": best["wide"] / best["modal"],
        # the peak time is an argmax: on a flat peak (these slow loops' are) rounding moves
        # it by samples, so it is left out of the relative difference and counted instead
        "modal_criteria_max_rel_diff": _rel(
            np.delete(out_modal, TPEAK, 0), np.delete(out_wide, TPEAK, 0)
        ),
        "modal_peak_time_moved": int(np.sum(out_modal[TPEAK] != out_wide[TPEAK])),
        "criteria_max_rel_diff": float(diff.max()) if diff.size else 0.0,
        "same_finite_pattern": same,
        "new_us_per_candidate": best["new"] / S * 1e6,
        "schur": schur_cost(phi, min(args.repeats, 3)),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
