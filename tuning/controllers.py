"""Controllers: the PID of eq. (7) and the IMC of eqs. (9)–(10).

A controller is turned into a *block*: the controller in series with the actuator
``Gv = 1/(τv s + 1)``, as a batch of state-space realisations with two inputs, the set-point
``r`` and the measurement ``ym``, and one output, the actuator force ``u`` (N). Keeping the
actuator inside the block lets the ideal derivative of eq. (7) be realised exactly: ``Gv·Gc``
is proper even though ``Gc`` alone is not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from tuning.errors import ConfigError
from tuning.plant import LinearPlant, TransferFunction, canonical

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Gains:
    """PID gains in the paper's standard form ``Kc (1 + 1/(τI s) + τD s)``.

    Parameters
    ----------
    kc : float
        Proportional gain Kc, N/m.
    ti : float or None
        Integral time τI, s; None (or inf) for no integral action.
    td : float or None
        Derivative time τD, s; None (or 0) for no derivative action.
    """

    kc: float
    ti: float | None = None
    td: float | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.kc):
            raise ConfigError(f"kc must be a finite number, N/m (got {self.kc!r})")
        if self.ti is not None and not (self.ti > 0):
            raise ConfigError(f"ti must be > 0, s, or left out for no integral (got {self.ti!r})")
        if self.td is not None and not (np.isfinite(self.td) and self.td >= 0):
            raise ConfigError(
                f"td must be >= 0, s, or left out for no derivative (got {self.td!r})"
            )

    def as_row(self) -> Array:
        """``[kc, ti, td]`` with ti = inf and td = 0 where the action is absent."""
        ti = np.inf if self.ti is None else float(self.ti)
        td = 0.0 if self.td is None else float(self.td)
        return np.array([float(self.kc), ti, td])

    def parallel(self) -> tuple[float, float, float]:
        """Parallel form ``(kp, ki, kd)`` with ``Gc = kp + ki/s + kd s``; N/m, N/(m·s), N·s/m."""
        kc, ti, td = self.as_row()
        return kc, kc / ti, kc * td

    def to_dict(self) -> dict[str, float | None]:
        """``{"kc", "ti", "td"}`` with None for absent actions."""
        return {"kc": float(self.kc), "ti": self.ti, "td": self.td}

    @property
    def label(self) -> str:
        """``P``, ``PI``, ``PD`` or ``PID``."""
        return "P" + ("I" if self.ti is not None else "") + ("D" if self.td else "")


@dataclass(frozen=True)
class Block:
    """A batch of S realisations of controller + actuator: inputs (r, ym), output u.

    ``dx/dt = A x + Br r + By ym``, ``u = C x + Dr r + Dy ym``.
    """

    A: Array  # (S, nk, nk)
    Br: Array  # (S, nk)
    By: Array  # (S, nk)
    C: Array  # (S, nk)
    Dr: Array  # (S,)
    Dy: Array  # (S,)

    @property
    def size(self) -> int:
        """Number of candidates S."""
        return self.A.shape[0]


@dataclass(frozen=True)
class PID:
    """The structure of the PID of eq. (7); the gains come separately, as a batch.

    Parameters
    ----------
    derivative : {"error", "measurement"}
        What the derivative acts on. ``"error"`` (the paper's eq. 7, the default) gives the
        actuator an initial kick ``Kc·τD·Δr/τv`` on a set-point step; ``"measurement"`` does not.
    filter_n : float or None
        Derivative filter ``τD s / (τD/N s + 1)``; None for the ideal derivative (the default).
    """

    derivative: Literal["error", "measurement"] = "error"
    filter_n: float | None = None

    def __post_init__(self) -> None:
        if self.derivative not in ("error", "measurement"):
            raise ConfigError(
                f"derivative must be 'error' or 'measurement' (got {self.derivative!r})"
            )
        if self.filter_n is not None and not (np.isfinite(self.filter_n) and self.filter_n > 0):
            raise ConfigError(f"filter_n must be > 0, or left out (got {self.filter_n!r})")

    def block(self, K: Array, tau_v: float | None) -> Block:
        """Realise controller + actuator for a batch of gains of one structure.

        Parameters
        ----------
        K : ndarray, shape (S, 3)
            Rows ``[kc, ti, td]``; all rows must share the structure (ti finite or all inf,
            td > 0 or all 0): `structure_groups` splits a mixed batch.
        tau_v : float or None
            Actuator time constant τv, s; None for no actuator lag (the controller alone,
            which needs a derivative filter when there is a derivative).
        """
        if tau_v is None:
            return self._controller_block(np.asarray(K, dtype=float))
        K = np.asarray(K, dtype=float)
        S = K.shape[0]
        kc, ti, td = K[:, 0], K[:, 1], K[:, 2]
        has_i = bool(np.isfinite(ti[0]))
        has_d = bool(td[0] > 0)
        filtered = has_d and self.filter_n is not None
        beta = 1.0 if self.derivative == "error" else 0.0
        # state order: [xi] [xf] xa
        ii = 0 if has_i else -1
        jf = (1 if has_i else 0) if filtered else -1
        ja = int(has_i) + int(filtered)
        nk = ja + 1
        A = np.zeros((S, nk, nk))
        Br = np.zeros((S, nk))
        By = np.zeros((S, nk))
        C = np.zeros((S, nk))
        Dr = np.zeros(S)
        Dy = np.zeros(S)
        inv_v = 1.0 / tau_v
        # actuator input p = kc (r - ym) + (kc/ti) xi + derivative part; dxa = (p - xa)/tau_v
        A[:, ja, ja] = -inv_v
        Br[:, ja] = kc * inv_v
        By[:, ja] = -kc * inv_v
        C[:, ja] = 1.0
        if has_i:
            Br[:, ii] = 1.0
            By[:, ii] = -1.0
            A[:, ja, ii] = kc / ti * inv_v
        if has_d and filtered:
            tau_f = td / self.filter_n
            g = kc * td / tau_f  # = kc * N
            A[:, jf, jf] = -1.0 / tau_f
            Br[:, jf] = beta / tau_f
            By[:, jf] = -1.0 / tau_f
            A[:, ja, jf] = -g * inv_v
            Br[:, ja] += g * beta * inv_v
            By[:, ja] += -g * inv_v
        elif has_d:
            # Gv·Kc·τD·s = (Kc τD/τv)(1 - Gv): feedthrough plus a correction through the actuator
            h = kc * td * inv_v
            Dr[:] = h * beta
            Dy[:] = -h
            Br[:, ja] -= h * beta * inv_v
            By[:, ja] += h * inv_v
        return Block(A, Br, By, C, Dr, Dy)

    def _controller_block(self, K: Array) -> Block:
        """The controller alone (no actuator): states [xi] [xf], output ``u``.

        ``u = Kc (r − ym) + (Kc/τI) xi + Kc N (β r − ym − xf)``, with ``dxi/dt = r − ym`` and
        ``τf dxf/dt = β r − ym − xf``, ``τf = τD/N``, β = 1 for a derivative on the error.
        """
        S = K.shape[0]
        kc, ti, td = K[:, 0], K[:, 1], K[:, 2]
        has_i = bool(np.isfinite(ti[0]))
        has_d = bool(td[0] > 0)
        if has_d and self.filter_n is None:
            raise ConfigError(
                "an ideal derivative needs an actuator lag to be realisable; give the PID a "
                "derivative filter (filter_n, e.g. 10) or the loop an actuator"
            )
        beta = 1.0 if self.derivative == "error" else 0.0
        nk = int(has_i) + int(has_d)
        A = np.zeros((S, nk, nk))
        Br = np.zeros((S, nk))
        By = np.zeros((S, nk))
        C = np.zeros((S, nk))
        Dr = kc.copy()
        Dy = -kc.copy()
        if has_i:
            Br[:, 0] = 1.0
            By[:, 0] = -1.0
            C[:, 0] = kc / ti
        if has_d:
            jf = nk - 1
            tau_f = td / self.filter_n
            g = kc * self.filter_n
            A[:, jf, jf] = -1.0 / tau_f
            Br[:, jf] = beta / tau_f
            By[:, jf] = -1.0 / tau_f
            C[:, jf] = -g
            Dr += g * beta
            Dy -= g
        return Block(A, Br, By, C, Dr, Dy)


def structure_groups(K: Array) -> list[Array]:
    """Indices of the rows of ``K`` (S, 3) grouped by PID structure (integral?, derivative?)."""
    K = np.asarray(K, dtype=float)
    key = np.isfinite(K[:, 1]).astype(int) * 2 + (K[:, 2] > 0).astype(int)
    return [np.flatnonzero(key == k) for k in np.unique(key)]


#: highest IMC filter order: beyond it the filter's poles, r points on a circle of radius 1/λ,
#: are too close together for a realisation in double precision to mean anything
MAX_IMC_ORDER = 20


@dataclass(frozen=True)
class IMC:
    """Internal model controller of eqs. (9)–(10) in its feedback form.

    ``Gc = 1 / (G̃(s) ((λ s + 1)^r − 1))`` for a minimum-phase model ``G̃`` (``G+ = 1``).

    Parameters
    ----------
    lam : float
        Filter time constant λ, s (the paper: 5).
    order : int or None
        Filter order r; None for the relative degree of the model (the paper: 4).
    model : {"loop", "plant"}
        ``"loop"``: G̃ = Gv·Gp·Gm, the whole path (reproduces the paper's IMC row);
        ``"plant"``: G̃ = Gp alone.
    """

    lam: float = 5.0
    order: int | None = None
    model: Literal["loop", "plant"] = "loop"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lam) and self.lam > 0):
            raise ConfigError(f"lambda must be > 0, s (got {self.lam!r})")
        if self.order is not None and not (isinstance(self.order, int) and self.order >= 1):
            raise ConfigError(f"order must be an integer >= 1 (got {self.order!r})")
        if self.model not in ("loop", "plant"):
            raise ConfigError(f"model must be 'loop' or 'plant' (got {self.model!r})")

    def zpk(
        self, gp: TransferFunction | LinearPlant, tau_v: float | None, tau_m: float | None
    ) -> tuple[Array, Array, float]:
        """Zeros, poles and gain of ``Gv·Gc`` (controller in series with the actuator).

        Built from the roots of the factors, so that the actuator (and, for ``model="loop"``,
        the sensor) cancel exactly rather than numerically. A lag that is None is absent:
        it is neither in the model nor in series with the controller. Given a `LinearPlant`,
        the plant's poles and zeros come from its realisation (eigenvalues; QZ), not from
        the roots of its polynomials.
        """
        plant_zeros, plant_poles, k_p = _zpk_of(gp)
        scale = max(1.0, float(np.max(np.abs(plant_zeros), initial=0)))
        if np.any(plant_zeros.real > 1e-9 * scale):
            bad = plant_zeros[plant_zeros.real > 1e-9 * scale]
            raise ConfigError(
                "IMC needs a minimum-phase model: the plant has zeros with positive real part "
                f"{np.round(bad, 6).tolist()}; use a PID for this plant"
            )
        scale = max(1.0, float(np.max(np.abs(plant_poles), initial=0.0)))
        if np.any(plant_poles.real >= -1e-12 * scale):
            bad = plant_poles[plant_poles.real >= -1e-12 * scale]
            raise ConfigError(
                f"IMC needs a stable plant: Gp has poles at {np.round(bad, 6).tolist()} (real "
                "part >= 0), which its feedback form would cancel, leaving a loop that cannot "
                "reject a load; use a PID for this plant"
            )
        lags = int(tau_v is not None) + int(tau_m is not None)
        rel = plant_poles.size - plant_zeros.size + (lags if self.model == "loop" else 0)
        low = max(rel, 1)  # at least the integrator of (λ s + 1)^r − 1
        r = low if self.order is None else self.order
        if r < low:
            raise ConfigError(
                f"IMC order r = {r} is below the model's relative degree {low}: the controller "
                f"would be improper; use order >= {low}"
            )
        if r > MAX_IMC_ORDER:
            raise ConfigError(
                f"IMC order r = {r} is above {MAX_IMC_ORDER}: the filter's poles crowd a circle "
                f"of radius 1/λ and the realisation loses all precision; use order <= "
                f"{MAX_IMC_ORDER} (the relative degree here is {low})"
            )
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            lam_r = np.float64(self.lam) ** r
            gain = 1.0 / (k_p * lam_r)
        if not (np.isfinite(lam_r) and lam_r > 0 and np.isfinite(gain) and gain != 0):
            raise ConfigError(
                f"IMC lambda = {self.lam:g} s with order {r} is out of range (λ^r or the "
                "controller's gain overflows); use a lambda nearer the plant's time constants"
            )
        # (λ s + 1)^r − 1 = 0  ⇔  λ s + 1 = exp(2πik/r), k = 0..r−1 (k = 0 is the integrator)
        filt_poles = (np.exp(2j * np.pi * np.arange(r) / r) - 1.0) / np.float64(self.lam)
        filt_poles = np.where(np.abs(filt_poles.imag) < 1e-14, filt_poles.real, filt_poles)
        zeros = plant_poles
        poles = np.concatenate([plant_zeros, filt_poles])
        if self.model == "loop" and tau_m is not None:
            # Gv·Gc = 1/(Gp·Gm·((λs+1)^r − 1)): the actuator cancels, the sensor adds a zero
            zeros = np.concatenate([zeros, [-1.0 / tau_m]])
            gain *= tau_m
        elif self.model == "plant" and tau_v is not None:
            # Gv·Gc = Gv/(Gp·((λs+1)^r − 1))
            poles = np.concatenate([poles, [-1.0 / tau_v]])
            gain /= tau_v
        return zeros, poles, float(gain)

    def transfer_function(
        self, gp: TransferFunction | LinearPlant, tau_v: float | None, tau_m: float | None
    ) -> TransferFunction:
        """``Gc`` itself (without the actuator), as polynomials, for reports and tests."""
        z, p, k = self.zpk(gp, tau_v, tau_m)
        num = np.real(np.poly(z)) * k
        den = np.real(np.poly(p))
        if tau_v is not None:
            num = np.polymul(num, [tau_v, 1.0])
        return TransferFunction(num, den)

    def block(
        self, gp: TransferFunction | LinearPlant, tau_v: float | None, tau_m: float | None
    ) -> Block:
        """Controller + actuator as one realisation (S = 1): a cascade of second-order sections."""
        z, p, k = self.zpk(gp, tau_v, tau_m)
        A, B, C, D = _cascade(_sections(z, p, k))
        return Block(A[None], B[None], -B[None], C[None], np.array([D]), np.array([-D]))


def _zpk_of(model: TransferFunction | LinearPlant) -> tuple[Array, Array, float]:
    """Zeros, poles and high-frequency gain k of ``Gp = k Π(s − z)/Π(s − p)``."""
    if isinstance(model, LinearPlant):
        zeros, poles = model.zeros(), model.poles()
        rel = poles.size - zeros.size
        if rel == 0:
            k = float(model.D)
        else:  # the first non-zero Markov parameter C A^(rel−1) B
            k = float(model.C @ np.linalg.matrix_power(model.A, rel - 1) @ model.B)
        return zeros, poles, k
    num = np.trim_zeros(model.num, "f")
    den = np.trim_zeros(model.den, "f")
    return np.roots(num), np.roots(den), float(num[0] / den[0])


def _groups(roots: Array) -> list[Array]:
    """Roots in groups of at most two: conjugate pairs kept together, reals paired up."""
    roots = np.asarray(roots, dtype=complex)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(roots), initial=0.0)))
    upper = roots[roots.imag > tol]
    real = np.sort(roots[np.abs(roots.imag) <= tol].real)
    groups = [np.array([r, np.conj(r)]) for r in upper]
    groups += [real[i : i + 2].astype(complex) for i in range(0, real.size, 2)]
    return groups


def _sections(z: Array, p: Array, k: float) -> Array:
    """Analog second-order sections ``[b0 b1 b2 a0 a1 a2]`` of a proper zpk system.

    Complex pairs stay together; zero pairs go with pole pairs first, so that every section
    is proper and the cascade is well conditioned.
    """
    pg = sorted(_groups(p), key=len, reverse=True)
    zg = sorted(_groups(z), key=len, reverse=True)
    if len(zg) > len(pg):
        raise ConfigError("IMC controller is improper: more zeros than poles")
    sos = []
    for i, poles in enumerate(pg):
        zeros = zg[i] if i < len(zg) else np.zeros(0)
        if zeros.size > poles.size:
            raise ConfigError("IMC controller cannot be split into proper sections")
        b = np.atleast_1d(np.real(np.poly(zeros))) * (k if i == 0 else 1.0)
        a = np.atleast_1d(np.real(np.poly(poles)))
        sos.append(np.concatenate([np.zeros(3 - b.size), b, np.zeros(3 - a.size), a]))
    return np.array(sos)


def _cascade(sos: Array) -> tuple[Array, Array, Array, float]:
    """State-space realisation of a cascade of analog second-order sections (SISO)."""
    A = np.zeros((0, 0))
    B = np.zeros(0)
    C = np.zeros(0)
    D = 1.0
    for section in sos:
        b, a = section[:3], section[3:]
        a1, b1 = np.trim_zeros(a, "f"), np.trim_zeros(b, "f")
        if a1.size == 1:  # a static gain
            As, Bs, Cs, Ds = np.zeros((0, 0)), np.zeros(0), np.zeros(0), float(b1[0] / a1[0])
        else:
            As, Bs, Cs, Ds = canonical(b1 if b1.size else np.zeros(1), a1)
        # series: the section takes the previous output y = C x + D u
        n1, n2 = A.shape[0], As.shape[0]
        An = np.zeros((n1 + n2, n1 + n2))
        An[:n1, :n1] = A
        An[n1:, :n1] = np.outer(Bs, C)
        An[n1:, n1:] = As
        Bn = np.concatenate([B, Bs * D])
        Cn = np.concatenate([Ds * C, Cs])
        A, B, C, D = An, Bn, Cn, Ds * D
    return A, B, C, D
