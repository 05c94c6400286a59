"""Ride comfort, road holding and rattle space of a suspension loop on a road.

The criteria engineers judge a suspension by, computed for every candidate of a batch:

- ``comfort``: the RMS of the body acceleration weighted by ISO 2631-1's Wk
  (`tuning.comfort`), m/s²; ``vdv``, its vibration dose value (∫ a_w⁴ dt)^¼, m/s^1.75;
  ``crest_factor``, its peak over its RMS;
- ``acc_rms``: the RMS of the unweighted body acceleration, m/s²;
- ``travel_rms`` and ``travel_max``: RMS and peak of the suspension travel Zs − Zus (the
  rattle space it uses), m;
- ``tyre_load_rms``: the RMS of the dynamic tyre load, N, and ``tyre_load_ratio``, the same
  relative to the static load (road holding: at 1 the tyre leaves the road on average once in
  a while).

They apply to a plant with the named outputs ``body_acceleration``, ``travel`` and
``tyre_load`` (`tuning.plant.QuarterCar`) on a scenario whose road is not flat.

How. The loop's outputs are rows of its states and inputs. With the Wk filter appended as
states driven by the body-acceleration row, the augmented loop is linear in its
piecewise-constant inputs, and its zero-order-hold discretisation is exact at the samples (the
same as the simulator's linear path). It is stepped once more by a small compiled replay that
accumulates, per output, the trapezoid sums of o² and o⁴ over the samples and the largest |o|:
RMS = √(Σ/T). On the sampled-data path the loop is not linear, but the process (actuator,
plant, sensor) is: the simulator records the command each candidate applied, and the replay
drives the process with it, exactly.

On an ISO 8608 road of waviness 2 the road velocity is white noise: the stationary RMS values are
then exact from one Lyapunov equation per candidate (`tuning.covariance`), with no sampling
noise: `stationary` gives them for a linear loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from tuning import criteria as criteria_table
from tuning import simulation as sim
from tuning.errors import ConfigError
from tuning.loop import Batch, Loop
from tuning.plant import LinearPlant
from tuning.scenario import Scenario

Array = NDArray[np.float64]

#: the criteria of a ride, in table order (`tuning.criteria`)
RIDE = criteria_table.RIDE

#: the RMS criteria, which the covariance analysis gives exactly on an ISO 8608 road
RMS = ("comfort", "acc_rms", "travel_rms", "tyre_load_rms", "tyre_load_ratio")

#: the plant outputs the criteria need
OUTPUTS = ("body_acceleration", "travel", "tyre_load")

# rows of the replayed outputs
_ACC, _WEIGHTED, _TRAVEL, _TYRE = range(4)


def has_outputs(plant: LinearPlant) -> bool:
    """Whether the plant has the outputs the ride criteria need (a quarter car)."""
    names = {o.name for o in plant.outputs}
    return all(n in names for n in OUTPUTS)


def applies(loop: Loop, scenario: Scenario) -> bool:
    """Whether the ride criteria are defined: a quarter car on a road that is not flat."""
    return has_outputs(loop.plant) and bool(np.any(scenario.inputs()[:, 1] != 0.0))


@dataclass(frozen=True)
class Columns:
    """Where the force, the road and the load are in a system's inputs, or None.

    ``u_row`` is the force the controller side puts at the plant input (``Cu x + Du w``); the
    load is added to it at the plant input.
    """

    road: int
    load: int | None


def rows(plant: LinearPlant, Cu: Array, Du: Array, offset: int, n: int, cols: Columns):
    """Output rows ``(C (S, 3, n), D (S, 3, m))`` of body acceleration, travel and tyre load.

    ``out = C_out x_plant + du (u + l) + dd road`` with ``u = Cu x + Du w``; the plant's states
    start at ``offset`` in the system's ``n`` states.

    Parameters
    ----------
    plant : LinearPlant
    Cu : (S, n) ndarray
    Du : (S, m) ndarray
        The force row of the system (before the load).
    offset, n : int
    cols : Columns
    """
    S, m = Du.shape
    C = np.zeros((S, 3, n))
    D = np.zeros((S, 3, m))
    npl = plant.n_states
    for i, name in enumerate(OUTPUTS):
        out = plant.output(name)
        C[:, i, offset : offset + npl] = out.C
        C[:, i] += out.du * Cu
        D[:, i] += out.du * Du
        if cols.load is not None:
            D[:, i, cols.load] += out.du
        D[:, i, cols.road] += out.dd
    return C, D


def with_weighting(A: Array, B: Array, C: Array, D: Array) -> tuple[Array, ...]:
    """Append the Wk filter, driven by the body-acceleration row, to S systems.

    Returns ``A, B, C, D`` of the augmented systems, with output rows body acceleration,
    Wk-weighted body acceleration, travel, tyre load.
    """
    from tuning.comfort import wk_state_space

    Aw, Bw, Cw, Dw = (np.asarray(a, dtype=float) for a in wk_state_space())
    Bw, Cw, Dw = Bw.reshape(-1), Cw.reshape(-1), float(np.asarray(Dw).reshape(-1)[0])
    S, n, _ = A.shape
    nw = Aw.shape[0]
    m = B.shape[2]
    acc_c, acc_d = C[:, 0], D[:, 0]
    Ax = np.zeros((S, n + nw, n + nw))
    Ax[:, :n, :n] = A
    Ax[:, n:, :n] = Bw[None, :, None] * acc_c[:, None, :]
    Ax[:, n:, n:] = Aw
    Bx = np.zeros((S, n + nw, m))
    Bx[:, :n] = B
    Bx[:, n:] = Bw[None, :, None] * acc_d[:, None, :]
    Cx = np.zeros((S, 4, n + nw))
    Dx = np.zeros((S, 4, m))
    Cx[:, _ACC, :n], Dx[:, _ACC] = acc_c, acc_d
    Cx[:, _WEIGHTED, :n], Dx[:, _WEIGHTED] = Dw * acc_c, Dw * acc_d
    Cx[:, _WEIGHTED, n:] = Cw
    Cx[:, _TRAVEL, :n], Dx[:, _TRAVEL] = C[:, 1], D[:, 1]
    Cx[:, _TYRE, :n], Dx[:, _TYRE] = C[:, 2], D[:, 2]
    return Ax, Bx, Cx, Dx


@njit(cache=True, nogil=True)
def _replay(phi, gam, C, D, w, out):  # pragma: no cover  (compiled)
    """Step ``x_{k+1} = phi x_k + gam w_k`` and accumulate the outputs ``o = C x + D w``.

    phi (S, n, n), gam (S, n, m), C (S, p, n), D (S, p, m); w (1 or S, K+1, m): the inputs,
    shared or per system. out (S, p, 3): trapezoid sums of o² and o⁴ over the samples (in
    units of the step), and max |o|.
    """
    S, n, _ = phi.shape
    p = C.shape[1]
    m = gam.shape[2]
    K1 = w.shape[1]
    x = np.zeros(n)
    xn = np.zeros(n)
    for s in range(S):
        ws = 0 if w.shape[0] == 1 else s
        x[:] = 0.0
        for i in range(p):
            out[s, i, 0] = 0.0
            out[s, i, 1] = 0.0
            out[s, i, 2] = 0.0
        for k in range(K1):
            half = 0.5 if (k == 0 or k == K1 - 1) else 1.0
            for i in range(p):
                o = 0.0
                for j in range(n):
                    o += C[s, i, j] * x[j]
                for j in range(m):
                    o += D[s, i, j] * w[ws, k, j]
                o2 = o * o
                out[s, i, 0] += half * o2
                out[s, i, 2] += half * o2 * o2
                if abs(o) > out[s, i, 1]:
                    out[s, i, 1] = abs(o)
            if k < K1 - 1:
                for a in range(n):
                    v = 0.0
                    for j in range(n):
                        v += phi[s, a, j] * x[j]
                    for j in range(m):
                        v += gam[s, a, j] * w[ws, k, j]
                    xn[a] = v
                x[:] = xn


def replay(A: Array, B: Array, C: Array, D: Array, w: Array, dt: float) -> Array:
    """The sums of the outputs of S continuous systems driven by held inputs.

    Parameters
    ----------
    A, B, C, D : ndarray
        (S, n, n), (S, n, m), (S, p, n), (S, p, m).
    w : (K+1, m) or (S, K+1, m) ndarray
        Inputs, held over each step.
    dt : float
        Step, s.

    Returns
    -------
    (S, p, 3) ndarray
        ``∫ o² dt`` and ``∫ o⁴ dt`` (trapezoid rule over the samples) and ``max |o|``.
    """
    S, n, _ = A.shape
    p = C.shape[1]
    batch = Batch(A, B, np.zeros((S, n)), np.zeros((S, B.shape[2])), np.zeros((S, n)), B[:, 0])
    phi, gam = sim.discretise(batch, dt)
    w3 = np.ascontiguousarray(w[None] if w.ndim == 2 else w, dtype=float)
    out = np.zeros((S, p, 3))
    sim._interruptible(
        _replay,
        np.ascontiguousarray(phi),
        np.ascontiguousarray(gam),
        np.ascontiguousarray(C),
        np.ascontiguousarray(D),
        w3,
        out,
    )
    out[:, :, 0] *= dt
    out[:, :, 2] *= dt
    return out


def from_sums(sums: Array, horizon: float, static_load: float) -> dict[str, Array]:
    """The ride criteria from the replay's sums (`replay`) of the four output rows.

    Parameters
    ----------
    sums : (S, 4, 3) ndarray
        Rows body acceleration, weighted body acceleration, travel, tyre load.
    horizon : float
        Length of the record T, s: an RMS is ``√(∫ o² dt / T)``.
    static_load : float
        Static tyre load, N (0: the ratio is undefined, NaN).
    """
    rms = np.sqrt(sums[:, :, 0] / horizon)
    with np.errstate(divide="ignore", invalid="ignore"):
        crest = sums[:, _WEIGHTED, 1] / rms[:, _WEIGHTED]
        ratio = rms[:, _TYRE] / static_load if static_load > 0 else np.full(rms.shape[0], np.nan)
    return {
        "comfort": rms[:, _WEIGHTED],
        "vdv": sums[:, _WEIGHTED, 2] ** 0.25,
        "crest_factor": crest,
        "acc_rms": rms[:, _ACC],
        "travel_rms": rms[:, _TRAVEL],
        "travel_max": sums[:, _TRAVEL, 1],
        "tyre_load_rms": rms[:, _TYRE],
        "tyre_load_ratio": ratio,
    }


def static_load(plant: LinearPlant) -> float:
    """The static tyre load of the plant's ``tyre_load`` output, N."""
    return float(plant.output("tyre_load").static)


def undefined(S: int) -> dict[str, Array]:
    """The ride criteria of a scenario that has none: NaN."""
    return {k: np.full(S, np.nan) for k in RIDE}


def check(loop: Loop) -> None:
    """Refuse a plant without the outputs the ride criteria need, in one line."""
    if not has_outputs(loop.plant):
        raise ConfigError(
            "ride comfort, road holding and travel need a quarter-car plant (kind = "
            "'quarter-car', which has body acceleration, travel and tyre load outputs)"
        )


def criteria(
    loop: Loop, scenario: Scenario, controller: object, K: Array | None, stable: NDArray[np.bool_]
) -> dict[str, Array]:
    """The ride criteria of every candidate, in a batch's order (NaN where undefined).

    Parameters
    ----------
    loop : Loop
    scenario : Scenario
    controller : PID, IMC, a baseline (`tuning.baselines`) or None (open loop)
    K : (S, 3) ndarray or None
        The PID gains, as given to `tuning.simulation.simulate`.
    stable : (S,) bool ndarray
        The simulator's verdict: unstable candidates get +inf, as every other criterion.
    """
    S = stable.size
    out = undefined(S)
    if not applies(loop, scenario):
        return out
    load = static_load(loop.plant)
    dt, T = scenario.dt, scenario.horizon

    def put(idx: NDArray[np.intp], sums: Array) -> None:
        for key, value in from_sums(sums, T, load).items():
            out[key][idx] = value

    if scenario.open_loop or controller is None:
        w = np.array(scenario.inputs())
        d = sim._steps(loop.delay, dt, "plant.delay")
        if d:  # the force reaches the plant after its dead time, as in the simulator
            w[d:, 0], w[:d, 0] = w[:-d, 0].copy(), 0.0
        b = loop.open()
        C, D = rows(loop.plant, b.Cu, b.Du, 0, b.A.shape[1], Columns(road=1, load=None))
        put(np.array([0]), replay(*with_weighting(b.A, b.B, C, D), w, dt))
    elif not sim.sampled(loop, controller):
        columns = sim._columns(scenario)
        w = np.ascontiguousarray(scenario.exogenous()[:, columns])
        cols = Columns(road=1, load=columns.index(2) if 2 in columns else None)
        for idx, batch in sim.batches(loop, controller, K):
            good = idx[stable[idx]]
            if not good.size:
                continue
            b = batch.select(columns).select_rows(stable[idx])
            C, D = rows(loop.plant, b.Cu, b.Du, 0, b.A.shape[1], cols)
            put(good, replay(*with_weighting(b.A, b.B, C, D), w, dt))
    else:
        K = np.atleast_2d(np.asarray(K, dtype=float))
        good = np.flatnonzero(stable)
        if good.size:
            _, ok, _, a = sim._run_sampled(loop, scenario, controller, K[good], True, True)
            good, a = good[ok], a[ok]
            m, d = sim.sample_period(loop, controller, scenario)
            ex = scenario.exogenous()
            K1 = ex.shape[0]
            w = np.zeros((good.size, K1, 3))
            w[:, :, 0] = a
            w[:, :, 1] = ex[:, 1]
            w[:, d:, 2] = ex[: K1 - d, 2]
            proc = loop.process()
            n = proc.A.shape[0]
            na = loop.actuator_states
            C, D = rows(
                loop.plant, proc.C[None, 1], proc.D[None, 1], na, n, Columns(road=1, load=2)
            )
            G = good.size
            A = np.broadcast_to(proc.A, (G, n, n))
            B = np.broadcast_to(proc.B, (G, n, 3))
            C, D = np.broadcast_to(C, (G, *C.shape[1:])), np.broadcast_to(D, (G, *D.shape[1:]))
            put(good, replay(*with_weighting(A, B, C, D), w, dt))
    if stationary_applies(loop, scenario, controller):
        out.update(stationary(loop, scenario, controller, K, stable))
    for v in out.values():
        v[~stable] = np.inf
    return out


def stationary_applies(loop: Loop, scenario: Scenario, controller: object) -> bool:
    """Whether the RMS criteria are exact from the covariance: a linear loop, an ISO 8608 road.

    The road is then the only input (no set-point, load or noise), and the loop linear: the
    closed loop of a continuous controller, a baseline, or the plant alone.
    """
    if scenario.road_model is None or not has_outputs(loop.plant):
        return False
    if scenario.has_load or scenario.has_noise or np.any(scenario.inputs()[:, 0] != 0.0):
        return False
    if scenario.open_loop or controller is None:
        return loop.delay == 0.0
    return not sim.sampled(loop, controller)


def road_driven(plant: LinearPlant, b: Batch, cols: Columns, a: float) -> tuple[Array, ...]:
    """The loop, its Wk filter and the road's shaping filter, driven by white noise alone.

    States ``[loop, Wk, z]`` with the road height z: ``dz/dt = −a z + ξ``. Returns ``A``
    (S, N, N), the noise column ``G`` (N, 1) of ξ, and the output rows ``C`` (S, 4, N) of body
    acceleration, weighted body acceleration, travel and tyre load.
    """
    C, D = rows(plant, b.Cu, b.Du, 0, b.A.shape[1], cols)
    Ax, Bx, Cx, Dx = with_weighting(b.A, b.B, C, D)
    S, N = Ax.shape[0], Ax.shape[1]
    A2 = np.zeros((S, N + 1, N + 1))
    A2[:, :N, :N] = Ax
    A2[:, :N, N] = Bx[:, :, cols.road]
    A2[:, N, N] = -a
    C2 = np.concatenate([Cx, Dx[:, :, cols.road : cols.road + 1]], axis=2)
    noise = np.zeros((N + 1, 1))
    noise[N, 0] = 1.0
    return A2, noise, C2


def stationary(
    loop: Loop, scenario: Scenario, controller: object, K: Array | None, stable: NDArray[np.bool_]
) -> dict[str, Array]:
    """The exact stationary RMS criteria (`RMS`) on the scenario's ISO 8608 road.

    The road height is the state of its shaping filter ``dz/dt = −a z + ξ`` (white ξ of
    intensity q, `tuning.roads.IsoRoad.filter`); appended to the loop and its Wk filter, the
    whole is driven by ξ alone, and its stationary covariance P solves ``A P + P Aᵀ + G q Gᵀ
    = 0`` (`tuning.covariance`). An RMS is ``√(c P cᵀ)``: exact, with no sampling noise and no
    dependence on the step or the horizon. Only where `stationary_applies`.
    """
    from tuning.covariance import rms as rms_of
    from tuning.covariance import stationary_covariance

    a, q = scenario.road_model.filter()
    S = stable.size
    out = {k: np.full(S, np.nan) for k in RMS}
    load = static_load(loop.plant)
    if scenario.open_loop or controller is None:
        b = loop.open()
        groups = [(np.array([0]), b, Columns(road=1, load=None))]
    else:
        groups = [(i, b, Columns(road=1, load=2)) for i, b in sim.batches(loop, controller, K)]
    for idx, b, cols in groups:
        keep = stable[idx]
        good = idx[keep]
        if not good.size:
            continue
        A2, noise, C2 = road_driven(loop.plant, b.select_rows(keep), cols, a)
        r = rms_of(stationary_covariance(A2, noise, np.array([q])), C2)
        for i in np.flatnonzero(~np.all(np.isfinite(r), axis=1)):
            reduced = _without_conserved_mode(A2[i], noise, C2[i])
            if reduced is not None:
                Ar, Gr, Cr = reduced
                r[i] = rms_of(stationary_covariance(Ar[None], Gr, np.array([q])), Cr[None])[0]
        out["acc_rms"][good] = r[:, _ACC]
        out["comfort"][good] = r[:, _WEIGHTED]
        out["travel_rms"][good] = r[:, _TRAVEL]
        out["tyre_load_rms"][good] = r[:, _TYRE]
        out["tyre_load_ratio"][good] = r[:, _TYRE] / load if load > 0 else np.nan
    for v in out.values():
        v[~stable] = np.inf
    return out


def _without_conserved_mode(A: Array, G: Array, C: Array) -> tuple[Array, Array, Array] | None:
    """The system without a mode at λ = 0 that the noise does not drive, or None.

    An integral of a signal that is itself a derivative (a PID's integral of the body velocity
    or acceleration) leaves a combination ℓᵀx of the states constant: ℓᵀA = 0. From rest it
    stays 0 when ℓᵀG = 0, the state lives in ℓ⊥ (A-invariant: A maps into it), and the
    stationary covariance is that of ``ż = QᵀAQ z + QᵀG ξ`` on an orthonormal basis Q of ℓ⊥:
    exact, where the Lyapunov equation of the whole is singular. ℓ is the left singular
    vector of A's smallest singular value, taken as zero when below ``n·1e3·eps`` of the
    largest (a structural zero computes to a few eps of it). The computed ℓ is off by about
    eps·σ₁/σₙ₋₁ (its angle to the next singular vector), so ℓᵀG of an undriven mode computes
    to that times ‖G‖: the mode counts as driven, and the variance as unbounded (None), only
    when |ℓᵀG| exceeds ``n·1e3·eps·σ₁/σₙ₋₁·‖G‖``.
    """
    U, sv, _ = np.linalg.svd(A)
    n = A.shape[0]
    tol = n * 1e3 * np.finfo(float).eps
    if sv[-1] > tol * sv[0] or (n > 1 and sv[-2] <= tol * sv[0]):
        return None  # no zero mode, or more than one
    ell = U[:, -1]
    gap = sv[0] / sv[-2] if n > 1 else 1.0
    if abs(ell @ G[:, 0]) > tol * gap * max(np.linalg.norm(G), 1.0):
        return None
    Q = U[:, :-1]
    return Q.T @ A @ Q, Q.T @ G, C @ Q


def stationary_response(loop: Loop, scenario: Scenario, controller: object, K: Array):
    """A `tuning.simulation.Response` with only the exact RMS criteria: no simulation at all.

    The fast path of a tuning run whose objective and constraints read only `RMS` criteria
    (and robustness) on an ISO 8608 road (`stationary_applies`): stability from the closed
    loops' eigenvalues, the RMS values from one Lyapunov equation per candidate.
    """
    K = np.atleast_2d(np.asarray(K, dtype=float))
    stable = np.ones(K.shape[0], dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for idx, batch in sim.batches(loop, controller, K):
            stable[idx] = ~sim.unstable(batch.A)
    w = scenario.inputs()
    return sim.Response(
        t=scenario.time(),
        r=scenario.reference(),
        road=w[:, 1],
        stable=stable,
        criteria=stationary(loop, scenario, controller, K, stable),
    )


def rms_only(names: set[str]) -> bool:
    """Whether criteria ``names`` are all exact from the covariance or from robustness."""
    from tuning.criteria import ROBUSTNESS

    return bool(names) and names <= set(RMS) | set(ROBUSTNESS)
