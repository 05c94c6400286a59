import numpy as np
import pytest

from tuning.errors import ConfigError
from tuning.signals import random_bumps, table


def test_table_is_right_continuous_and_zero_before():
    s = table([1.0, 2.0], [3.0, -1.0], "x")
    assert s.sample(np.array([0.0, 0.999, 1.0, 1.5, 2.0, 9.0])).tolist() == [0, 0, 3, 3, -1, -1]


def test_random_road_is_seeded_and_bounded():
    a = random_bumps(7, (-0.05, 0.04), (1.0, 5.0), 100.0, 300.0, "road")
    b = random_bumps(7, (-0.05, 0.04), (1.0, 5.0), 100.0, 300.0, "road")
    c = random_bumps(8, (-0.05, 0.04), (1.0, 5.0), 100.0, 300.0, "road")
    np.testing.assert_array_equal(a.values, b.values)
    assert not np.array_equal(a.values[:5], c.values[:5])
    t = np.linspace(0, 400, 40001)
    v = a.sample(t)
    assert np.all(v[t < 100] == 0) and np.all(v[t >= 300] == 0)
    assert v.min() >= -0.05 and v.max() <= 0.04
    assert np.all(np.diff(a.times) <= 5.0 + 1e-12)


@pytest.mark.parametrize(
    "args,msg",
    [
        (((0.1, -0.1), (1, 2), 0, 10), "amplitude"),
        (((-0.1, 0.1), (0, 2), 0, 10), "duration"),
        (((-0.1, 0.1), (1, 2), 10, 5), "start < stop"),
    ],
)
def test_random_road_rejects_bad_parameters(args, msg):
    with pytest.raises(ConfigError, match=msg):
        random_bumps(0, *args, "road")


def test_random_road_refuses_absurd_windows():
    with pytest.raises(ConfigError, match="segments"):
        random_bumps(0, (-0.1, 0.1), (2.0, 15.0), 0.0, 1e8, "road")
