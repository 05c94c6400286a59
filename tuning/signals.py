"""Input signals of a scenario: set-point, road profile and open-loop force.

Every signal is piecewise constant in time, so that a zero-order-hold discretisation of the
loop is exact at the sample instants. Signals are data (numbers and tables in a TOML config),
never code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuning.errors import ConfigError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PiecewiseConstant:
    """A signal that takes ``values[i]`` from ``times[i]`` on, and 0 before ``times[0]``.

    Parameters
    ----------
    times : ndarray
        Strictly increasing switching instants, s.
    values : ndarray
        Level from each instant on (unit of the signal: m or N).
    """

    times: Array
    values: Array

    def sample(self, t: Array) -> Array:
        """The signal at the instants ``t`` (s), right-continuous."""
        idx = np.searchsorted(self.times, t, side="right") - 1
        out = np.where(idx >= 0, self.values[np.clip(idx, 0, None)], 0.0)
        return out.astype(float)

    @property
    def final(self) -> float:
        """The last level."""
        return float(self.values[-1])


def constant(value: float) -> PiecewiseConstant:
    """A signal equal to ``value`` from t = 0 on."""
    return PiecewiseConstant(np.array([0.0]), np.array([float(value)]))


def table(times: list[float], values: list[float], key: str) -> PiecewiseConstant:
    """A piecewise-constant signal from a config table, validated.

    Parameters
    ----------
    times, values : list of float
        Switching instants (s) and levels; same length, times strictly increasing and >= 0.
    key : str
        Config key, for error messages.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    v = np.asarray(values, dtype=float).reshape(-1)
    if t.size == 0 or t.size != v.size:
        raise ConfigError(
            f"{key}: times and values must be non-empty lists of the same length "
            f"(got {t.size} times, {v.size} values)"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise ConfigError(f"{key}: times and values must be finite numbers")
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        raise ConfigError(f"{key}.times must be >= 0 and strictly increasing (got {t.tolist()})")
    return PiecewiseConstant(t, v)


#: most segments a random road may have (a guard against absurd windows)
MAX_SEGMENTS = 1_000_000


def random_bumps(
    seed: int,
    amplitude: tuple[float, float],
    duration: tuple[float, float],
    start: float,
    stop: float,
    key: str,
) -> PiecewiseConstant:
    """A seeded random bump-and-hole road in the spirit of the paper's Figure 3b.

    Between ``start`` and ``stop`` the road is a sequence of flat segments, each of a duration
    drawn uniformly from ``duration`` and a height drawn uniformly from ``amplitude``;
    it is 0 before ``start`` and from ``stop`` on.

    Parameters
    ----------
    seed : int
        Seed of `numpy.random.default_rng`; the same seed gives the same road.
    amplitude : (float, float)
        Lowest and highest road height, m (a negative height is a hole).
    duration : (float, float)
        Shortest and longest segment, s.
    start, stop : float
        Window of the random road, s.
    key : str
        Config key, for error messages.
    """
    lo, hi = (float(a) for a in amplitude)
    dmin, dmax = (float(d) for d in duration)
    if not lo <= hi:
        raise ConfigError(
            f"{key}.amplitude must be [low, high] with low <= high (got [{lo}, {hi}])"
        )
    if not 0 < dmin <= dmax:
        raise ConfigError(
            f"{key}.duration must be [min, max] with 0 < min <= max, s (got [{dmin}, {dmax}])"
        )
    if not 0 <= start < stop:
        raise ConfigError(f"{key}: need 0 <= start < stop, s (got start={start}, stop={stop})")
    if (stop - start) / dmin > MAX_SEGMENTS:
        raise ConfigError(
            f"{key}: a {stop - start:g} s window of segments from {dmin:g} s would hold up to "
            f"{(stop - start) / dmin:.3g} segments; use at most {MAX_SEGMENTS:,} (a longer "
            "duration or a shorter window)"
        )
    rng = np.random.default_rng(seed)
    times = [float(start)]
    values = []
    t = float(start)
    while t < stop:
        values.append(float(rng.uniform(lo, hi)))
        t += float(rng.uniform(dmin, dmax))
        times.append(min(t, float(stop)))
    values.append(0.0)
    return PiecewiseConstant(np.array(times), np.array(values))
