"""Plants: the paper's quarter-car suspension and a generic SISO linear plant.

Every plant is reduced to one `LinearPlant`: state-space matrices with a force
input ``u`` (N for the suspension), an optional road input ``d`` (m) and one
output ``y`` (m), plus its transfer functions as exact polynomial pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tuning.errors import ConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TransferFunction:
    """A rational transfer function ``num(s) / den(s)``.

    Parameters
    ----------
    num, den : ndarray
        Polynomial coefficients in descending powers of ``s``.
    """

    num: Array
    den: Array

    def __call__(self, s: complex) -> complex:
        """Evaluate at the complex frequency ``s`` (rad/s)."""
        return complex(np.polyval(self.num, s) / np.polyval(self.den, s))

    @property
    def relative_degree(self) -> int:
        """Degree of the denominator minus degree of the numerator."""
        return (len(np.trim_zeros(self.den, "f")) - 1) - (len(np.trim_zeros(self.num, "f")) - 1)


@dataclass(frozen=True)
class LinearPlant:
    """A SISO linear plant with an optional disturbance input.

    ``dx/dt = A x + B u + E d``, ``y = C x + D u``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,)
        Input column for the actuator force ``u``.
    E : ndarray, shape (n,)
        Input column for the road/disturbance ``d`` (zeros if the plant has none).
    C : ndarray, shape (n,)
        Output row.
    D : float
        Feedthrough from ``u`` to ``y``.
    gp : TransferFunction
        ``Y/U``, exact polynomials.
    gd : TransferFunction
        ``Y/D``, exact polynomials.
    """

    A: Array
    B: Array
    E: Array
    C: Array
    D: float
    gp: TransferFunction
    gd: TransferFunction
    name: str = "plant"

    @property
    def n_states(self) -> int:
        """Number of plant states."""
        return self.A.shape[0]

    def dc_gain(self) -> float:
        """Static gain ``Gp(0)`` of ``Y/U``."""
        return float(self.gp.num[-1] / self.gp.den[-1])


@dataclass(frozen=True)
class QuarterCar:
    """The quarter-car active suspension of the paper (eqs. 1–6, Table 1).

    Parameters
    ----------
    ms : float
        Sprung mass Ms, kg.
    mus : float
        Unsprung mass Mus, kg.
    cs : float
        Damping coefficient Cs of the shock absorber, N·s/m.
    ks : float
        Suspension stiffness Ks, N/m.
    kus : float
        Tyre stiffness Kus, N/m.
    """

    ms: float = 243.0
    mus: float = 40.0
    cs: float = 370.0
    ks: float = 14671.0
    kus: float = 124660.0
    name: str = field(default="quarter-car", compare=False)

    def __post_init__(self) -> None:
        for key in ("ms", "mus", "ks", "kus"):
            value = getattr(self, key)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"plant.{key} must be a finite number > 0 (got {value!r})")
        if not np.isfinite(self.cs) or self.cs < 0:
            raise ConfigError(f"plant.cs must be a finite number >= 0 (got {self.cs!r})")

    def state_space(self) -> tuple[Array, Array, Array, Array, float]:
        """Matrices A, B, E, C, D of eq. (5); states Zs, dZs/dt, Zus, dZus/dt.

        Returns
        -------
        A : ndarray, shape (4, 4)
        B : ndarray, shape (4,)
            Force input column (1/kg).
        E : ndarray, shape (4,)
            Road input column (1/s²).
        C : ndarray, shape (4,)
            Output ``y = Zs - Zus`` (m).
        D : float
        """
        ms, mus, cs, ks, kus = self.ms, self.mus, self.cs, self.ks, self.kus
        A = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-ks / ms, -cs / ms, ks / ms, cs / ms],
                [0.0, 0.0, 0.0, 1.0],
                [ks / mus, cs / mus, -(ks + kus) / mus, -cs / mus],
            ]
        )
        B = np.array([0.0, 1.0 / ms, 0.0, -1.0 / mus])
        E = np.array([0.0, 0.0, 0.0, kus / mus])
        C = np.array([1.0, 0.0, -1.0, 0.0])
        return A, B, E, C, 0.0

    def denominator(self) -> Array:
        """The quartic of eq. (6): (Ms s²+Cs s+Ks)(Mus s²+Cs s+Ks+Kus) − (Cs s+Ks)²."""
        ms, mus, cs, ks, kus = self.ms, self.mus, self.cs, self.ks, self.kus
        prod = np.polymul([ms, cs, ks], [mus, cs, ks + kus])
        return np.polysub(prod, np.polymul([cs, ks], [cs, ks]))

    def gp(self) -> TransferFunction:
        """``Gp = Y/U`` of eq. (6a): ((Ms+Mus) s² + Kus) / quartic, in m/N."""
        return TransferFunction(np.array([self.ms + self.mus, 0.0, self.kus]), self.denominator())

    def gd(self) -> TransferFunction:
        """``Gd = Y/Zo`` of eq. (6b): −Kus Ms s² / quartic, dimensionless."""
        return TransferFunction(np.array([-self.kus * self.ms, 0.0, 0.0]), self.denominator())

    def linear_plant(self) -> LinearPlant:
        """This suspension as a `LinearPlant`."""
        A, B, E, C, D = self.state_space()
        return LinearPlant(A, B, E, C, D, self.gp(), self.gd(), name=self.name)


def canonical(b: Array, a: Array) -> tuple[Array, Array, Array, float]:
    """Controllable canonical realisation of a proper SISO ``b(s)/a(s)``."""
    a = np.asarray(a, dtype=float)
    bb = np.zeros(a.size)
    bb[a.size - np.asarray(b).size :] = b
    bb, a = bb / a[0], a / a[0]
    n = a.size - 1
    A = np.zeros((n, n))
    A[0, :] = -a[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros(n)
    B[0] = 1.0
    D = float(bb[0])
    return A, B, bb[1:] - D * a[1:], D


def plant_from_tf(num: list[float], den: list[float], name: str = "plant") -> LinearPlant:
    """A generic SISO plant from numerator and denominator coefficients.

    Parameters
    ----------
    num, den : list of float
        Coefficients of ``Y/U`` in descending powers of ``s``; proper (deg num <= deg den).

    Returns
    -------
    LinearPlant
        Realised in controllable canonical form, without a disturbance input.
    """
    numa = np.trim_zeros(np.asarray(num, dtype=float), "f")
    dena = np.trim_zeros(np.asarray(den, dtype=float), "f")
    if dena.size < 2:
        raise ConfigError("plant.den must have degree >= 1 (e.g. den = [1.0, 1.0] for 1/(s+1))")
    if numa.size == 0:
        raise ConfigError("plant.num must have a non-zero coefficient (e.g. num = [1.0])")
    if numa.size > dena.size:
        raise ConfigError(
            f"plant is improper: deg num = {numa.size - 1} > deg den = {dena.size - 1}; "
            "give a proper transfer function"
        )
    if not (np.all(np.isfinite(numa)) and np.all(np.isfinite(dena))):
        raise ConfigError("plant.num and plant.den must be finite numbers")
    A, B, c_row, d = canonical(numa, dena)
    gp = TransferFunction(numa, dena)
    gd = TransferFunction(np.array([0.0]), dena)
    return LinearPlant(A, B, np.zeros(A.shape[0]), c_row, d, gp, gd, name=name)


def plant_from_ss(
    A: list[list[float]],
    B: list[float],
    C: list[float],
    D: float = 0.0,
    E: list[float] | None = None,
    name: str = "plant",
) -> LinearPlant:
    """A generic SISO plant from state-space matrices.

    Parameters
    ----------
    A : (n, n) nested list
    B, C : length-n lists
        Input column and output row.
    D : float
        Feedthrough.
    E : length-n list, optional
        Disturbance input column (zeros if omitted).
    """
    Aa = np.asarray(A, dtype=float)
    if Aa.ndim != 2 or Aa.shape[0] != Aa.shape[1] or Aa.shape[0] == 0:
        raise ConfigError(f"plant.A must be a square n×n matrix (got shape {Aa.shape})")
    n = Aa.shape[0]
    Ba = np.asarray(B, dtype=float).reshape(-1)
    Ca = np.asarray(C, dtype=float).reshape(-1)
    Ea = np.zeros(n) if E is None else np.asarray(E, dtype=float).reshape(-1)
    for key, vec in (("B", Ba), ("C", Ca), ("E", Ea)):
        if vec.size != n:
            raise ConfigError(f"plant.{key} must have {n} entries to match A (got {vec.size})")
    for key, arr in (("A", Aa), ("B", Ba), ("C", Ca), ("E", Ea)):
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"plant.{key} must contain finite numbers only")
    gp = _ss_to_tf(Aa, Ba, Ca, float(D))
    gd = _ss_to_tf(Aa, Ea, Ca, 0.0)
    return LinearPlant(Aa, Ba, Ea, Ca, float(D), gp, gd, name=name)


def _ss_to_tf(A: Array, B: Array, C: Array, D: float) -> TransferFunction:
    """Transfer function of a SISO realisation, by ``det(sI - A + B C) - det(sI - A)`` (Leverrier).

    Numerical; terms below 1e-12 relative to the largest coefficient are set to zero so that
    a later model inversion (IMC) does not see spurious high-order terms.
    """
    den = np.poly(A)
    num = np.poly(A - np.outer(B, C)) - den + D * den
    scale = max(np.max(np.abs(num)), 1e-300)
    num = np.where(np.abs(num) < 1e-12 * scale, 0.0, num)
    num = np.trim_zeros(num, "f")
    return TransferFunction(num if num.size else np.array([0.0]), den)
