"""Scenarios: what drives the loop (set-point, road, open-loop force) and for how long."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from tuning.errors import ConfigError
from tuning.signals import PiecewiseConstant, constant

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Scenario:
    """A simulation scenario.

    Parameters
    ----------
    name : str
        Name in the config (``"1"``, ``"2"``, ``"A"`` ...).
    horizon : float
        Final time, s.
    dt : float
        Sample step, s; inputs are held constant over each step (zero-order hold).
    setpoint : PiecewiseConstant
        Set-point of ``y = Zs - Zus``, m (closed loop only).
    road : PiecewiseConstant
        Road height ``Zo``, m.
    force : PiecewiseConstant or None
        Actuator force, N. Given: an open-loop scenario (no controller). None: closed loop.
    description : str
        One line for reports.
    """

    name: str
    horizon: float
    dt: float
    setpoint: PiecewiseConstant = field(default_factory=lambda: constant(0.0))
    road: PiecewiseConstant = field(default_factory=lambda: constant(0.0))
    force: PiecewiseConstant | None = None
    description: str = ""

    def __post_init__(self) -> None:
        key = f"scenarios.{self.name}"
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"{key}.dt must be > 0, s (got {self.dt})")
        if not (np.isfinite(self.horizon) and self.horizon > self.dt):
            raise ConfigError(
                f"{key}.horizon must be larger than dt = {self.dt} s (got {self.horizon})"
            )
        if self.n_steps > 20_000_000:
            raise ConfigError(
                f"{key}: horizon/dt = {self.n_steps:.3g} steps is too many; use at most 2e7"
            )

    @property
    def open_loop(self) -> bool:
        """True when the scenario drives the plant with a given force, no controller."""
        return self.force is not None

    @property
    def n_steps(self) -> int:
        """Number of steps ``K``; samples are ``t_k = k dt`` for k = 0..K."""
        return int(round(self.horizon / self.dt))

    def time(self) -> Array:
        """Sample instants ``t_k``, s (read-only)."""
        return self._samples[0]

    def inputs(self) -> Array:
        """Sampled inputs ``w_k``, (K+1, 2): columns [set-point or force, road] (read-only)."""
        return self._samples[1]

    def reference(self) -> Array:
        """The set-point the error is measured against, m (zero in open loop; read-only)."""
        return self._samples[2]

    @cached_property
    def _samples(self) -> tuple[Array, Array, Array]:
        t = np.arange(self.n_steps + 1) * self.dt
        first = self.force if self.force is not None else self.setpoint
        w = np.column_stack([first.sample(t), self.road.sample(t)])
        r = np.zeros_like(t) if self.open_loop else w[:, 0].copy()
        for a in (t, w, r):
            a.flags.writeable = False
        return t, w, r
