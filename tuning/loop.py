"""The feedback loop of the paper's Figure 5, assembled as a batch of state-space systems.

Controller + actuator (a `Block`) drive the plant; the sensor ``Gm = 1/(τm s + 1)`` closes the
loop: ``e = r − ym``. The closed loop of each candidate has inputs ``w = [r, road]`` and two
outputs, the plant output ``y`` (m for the suspension) and the control input ``u`` (N).
A loop may have no actuator lag (the controller drives the plant directly) and no sensor lag
(``ym = y``); a plant with feedthrough then closes an algebraic loop, solved exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuning.controllers import Block
from tuning.errors import ConfigError
from tuning.plant import LinearPlant, TransferFunction

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Batch:
    """S continuous-time linear systems with two inputs and outputs ``y`` and ``u``.

    ``dx/dt = A x + B w``, ``y = Cy x + Dy w``, ``u = Cu x + Du w``.
    """

    A: Array  # (S, n, n)
    B: Array  # (S, n, 2)
    Cy: Array  # (S, n)
    Dy: Array  # (S, 2)
    Cu: Array  # (S, n)
    Du: Array  # (S, 2)

    @property
    def size(self) -> int:
        """Number of systems S."""
        return self.A.shape[0]


@dataclass(frozen=True)
class Loop:
    """Plant + actuator + sensor; the controller comes as a `Block`.

    Parameters
    ----------
    plant : LinearPlant, or a python-control ``TransferFunction`` / ``StateSpace``
        A SISO continuous-time python-control system is converted with
        `tuning.interop.plant_from_control`.
    tau_v : float or None
        Actuator time constant τv, s (``Gv = 1/(τv s + 1)``; the paper: 10); None (the
        default) for no actuator lag.
    tau_m : float or None
        Sensor time constant τm, s (``Gm = 1/(τm s + 1)``; the paper: 30); None (the default)
        for no sensor lag (``ym = y``).
    """

    plant: LinearPlant
    tau_v: float | None = None
    tau_m: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.plant, LinearPlant):
            from tuning.interop import plant_from_control

            object.__setattr__(self, "plant", plant_from_control(self.plant))
        for key, value in (("actuator.tau", self.tau_v), ("sensor.tau", self.tau_m)):
            if value is None:
                continue
            if isinstance(value, bool) or not (
                isinstance(value, int | float | np.floating | np.integer)
                and np.isfinite(value)
                and value > 0
            ):
                raise ConfigError(
                    f"{key} must be a finite time constant > 0, s, or None for none (got {value!r})"
                )

    def path(self) -> TransferFunction:
        """The whole path ``Gv·Gp·Gm`` seen by the controller, exact polynomials."""
        gp = self.plant.gp
        den = gp.den
        for tau in (self.tau_v, self.tau_m):
            if tau is not None:
                den = np.polymul(den, [tau, 1.0])
        return TransferFunction(gp.num.copy(), np.asarray(den, dtype=float))

    def ultimate_point(self) -> tuple[float, float]:
        """Ultimate gain Ku (units of u per unit of y) and period Pu (s) of the path Gv·Gp·Gm.

        The gain margin and its phase-crossover frequency, from python-control's `margin`
        (the paper finds Kcr ≈ 1.9·10⁷ and Pcr = 2.85 s by root locus). A property of the
        loop: the rule tuners, the default bounds and the default step all start from it.

        Raises
        ------
        ConfigError
            If the phase never crosses −180° (no finite ultimate gain).
        """
        import control as ct

        path = self.path()
        gm, _, wcg, _ = ct.margin(ct.tf(path.num, path.den))
        if not (np.isfinite(gm) and np.isfinite(wcg) and gm > 0 and wcg > 0):
            raise ConfigError(
                "the loop has no finite ultimate gain (its phase never crosses -180°): "
                "the Ziegler-Nichols and Tyreus-Luyben rules do not apply; use an optimiser"
            )
        return float(gm), float(2 * np.pi / wcg)

    def closed(self, block: Block) -> Batch:
        """The closed loop for every candidate of a block; states [plant, block, sensor]."""
        if self.tau_m is None:
            return self._closed_direct(block)
        p = self.plant
        S, nk = block.size, block.A.shape[1]
        npl = p.n_states
        n = npl + nk + 1
        im = n - 1
        Cu = np.zeros((S, n))
        Cu[:, npl:im] = block.C
        Cu[:, im] = block.Dy
        Du = np.zeros((S, 2))
        Du[:, 0] = block.Dr
        A, B, Cy, Dy = self._plant_rows(Cu, Du)
        A[:, npl:im, npl:im] = block.A
        A[:, npl:im, im] = block.By
        B[:, npl:im, 0] = block.Br
        A[:, im, :] = Cy / self.tau_m
        A[:, im, im] -= 1.0 / self.tau_m
        B[:, im, :] = Dy / self.tau_m
        return Batch(A, B, Cy, Dy, Cu, Du)

    def _plant_rows(self, Cu: Array, Du: Array) -> tuple[Array, Array, Array, Array]:
        """The closed loop's plant rows and outputs, given ``u = Cu z + Du w`` (S rows).

        Returns A and B with the plant's rows filled in (the others zero), and ``y = Cy z +
        Dy w``.
        """
        p = self.plant
        S, n = Cu.shape
        npl = p.n_states
        Cy = p.D * Cu
        Cy[:, :npl] += p.C
        Dy = p.D * Du
        A = np.zeros((S, n, n))
        B = np.zeros((S, n, 2))
        A[:, :npl, :npl] = p.A
        A[:, :npl, :] += p.B[None, :, None] * Cu[:, None, :]
        B[:, :npl, :] = p.B[None, :, None] * Du[:, None, :]
        B[:, :npl, 1] += p.E
        return A, B, Cy, Dy

    def _closed_direct(self, block: Block) -> Batch:
        """The closed loop without a sensor lag (``ym = y``); states [plant, block].

        ``u = Cb xb + Dr r + Dy y`` and ``y = C x + D u`` give ``u = k (Dy C x + Cb xb + Dr r)``
        with ``k = 1/(1 − Dy D)``; a candidate with ``Dy D = 1`` has no solution (an ill-posed
        loop) and gets non-finite matrices, which the simulator flags as unstable.
        """
        p = self.plant
        S, nk = block.size, block.A.shape[1]
        npl = p.n_states
        n = npl + nk
        with np.errstate(divide="ignore", invalid="ignore"):
            k = 1.0 / (1.0 - block.Dy * p.D)
        Cu = np.zeros((S, n))
        Cu[:, :npl] = (k * block.Dy)[:, None] * p.C
        Cu[:, npl:] = k[:, None] * block.C
        Du = np.zeros((S, 2))
        Du[:, 0] = k * block.Dr
        A, B, Cy, Dy = self._plant_rows(Cu, Du)
        A[:, npl:, npl:] += block.A
        A[:, npl:, :] += block.By[:, :, None] * Cy[:, None, :]
        B[:, npl:, :] = block.By[:, :, None] * Dy[:, None, :]
        B[:, npl:, 0] += block.Br
        return Batch(A, B, Cy, Dy, Cu, Du)

    def open(self) -> Batch:
        """The plant alone with inputs ``w = [force, road]`` (open-loop scenarios A–D)."""
        p = self.plant
        n = p.n_states
        B = np.column_stack([p.B, p.E])[None]
        Dy = np.array([[p.D, 0.0]])
        Du = np.array([[1.0, 0.0]])
        return Batch(p.A[None].copy(), B, p.C[None].copy(), Dy, np.zeros((1, n)), Du)
