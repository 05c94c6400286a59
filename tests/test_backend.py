"""How a batch is split over the processes that score it (`tuning.backend.split`)."""

from __future__ import annotations

import numpy as np
import pytest

from tuning import backend
from tuning.controllers import PID
from tuning.loop import Loop
from tuning.plant import QuarterCar
from tuning.scenario import Scenario
from tuning.signals import constant
from tuning.simulation import simulate

LOOP = Loop(QuarterCar().linear_plant(), 10.0, 30.0)  # the paper's actuator and sensor


@pytest.fixture
def speeds(monkeypatch):
    """A fresh table of measured speeds, restored afterwards."""
    table: dict[int, float] = {}
    monkeypatch.setattr(backend, "_SPEED", table)
    return table


def _sizes(parts):
    return [len(p) for p in parts]


def _covers(parts, S):
    return np.array_equal(np.concatenate(parts), np.arange(S))


def test_equal_chunks_until_a_speed_is_measured(speeds):
    parts = backend.split(1024, 2)
    assert _sizes(parts) == [512, 512] and _covers(parts, 1024)
    assert _sizes(backend.split(1000, 3)) == [334, 333, 333]


@pytest.mark.parametrize(
    ("n", "speed", "S"),
    [(2, 1.6, 1024), (2, 0.25, 1024), (2, 4.0, 1024), (3, 0.5, 1000), (4, 2.0, 20000)],
)
def test_this_process_gets_its_share_of_the_measured_speeds(speeds, n, speed, S):
    # the chunk here is S / (1 + (n - 1) speed) (the workers together score (n - 1) speed
    # times as fast), to the nearest multiple of the grain; the workers share the rest in
    # equal chunks to the grain, and the last takes what remains
    speeds[n] = speed
    parts = backend.split(S, n)
    assert len(parts) == n and _covers(parts, S)
    g = backend.GRAIN
    assert abs(len(parts[0]) - S / (1 + (n - 1) * speed)) <= g / 2
    assert all(len(p) % g == 0 for p in parts[:-1])
    each = (S - len(parts[0])) / (n - 1)
    assert all(abs(len(p) - each) <= g for p in parts[1:])


def test_small_batches_are_split_equally(speeds):
    # below 4 n GRAIN candidates a measured speed is not used: equal chunks, as before
    speeds[2] = 4.0
    assert _sizes(backend.split(4 * 2 * backend.GRAIN - 1, 2)) == [64, 63]


def test_measured_speed_is_a_running_mean_kept_in_range(speeds):
    # rates k / t: this process 500 / 0.05 = 10,000/s, the worker 524 / 0.0262 = 20,000/s:
    # ratio 2; then ratio 1 (both 10,000/s): the running estimate (1 - w) 2 + w 1 (a few
    # divisions and a mean, each correctly rounded: within 1e-15 relative; 1e-12 is loose)
    backend.measured(2, [500, 524], [0.05, 0.0262])
    assert speeds[2] == pytest.approx(2.0, rel=1e-12)
    backend.measured(2, [500, 500], [0.05, 0.05])
    w = backend.SPEED_WEIGHT
    assert speeds[2] == pytest.approx((1 - w) * 2.0 + w * 1.0, rel=1e-12)
    speeds.clear()
    backend.measured(2, [500, 500], [0.05, 1e-6])  # a worker seemingly 5e4 times as fast
    assert speeds[2] == backend.SPEED_RANGE[1]
    backend.measured(2, [500, 500], [0.05, 0.0])  # no time: not a measurement
    assert speeds[2] == backend.SPEED_RANGE[1]


def test_an_uneven_split_changes_no_number(speeds):
    # the split is timing-dependent, the numbers must not be: a lane of the kernel does the
    # same operations in the same order whatever its chunk (`tuning._kernel.spans`), and the
    # modal form is built per candidate; so bit for bit against one process
    rng = np.random.default_rng(3)
    K = np.column_stack(
        [10 ** rng.uniform(3, 5, 1024), rng.uniform(5, 80, 1024), rng.uniform(0, 8, 1024)]
    )
    sc = Scenario("1", 30.0, 0.01, setpoint=constant(0.05))
    serial = simulate(LOOP, sc, PID(), K)
    for speed in (0.4, 2.5):
        speeds[2] = speed
        assert len(backend.split(1024, 2)[0]) != 512
        par = simulate(LOOP, sc, PID(), K, n_jobs=2)
        for k in serial.criteria:
            np.testing.assert_array_equal(serial[k], par[k], err_msg=k)
        np.testing.assert_array_equal(serial.stable, par.stable)


def _fail(message):
    raise ValueError(message)


def _pid_and_sum(a, b):
    import os

    return os.getpid(), a + b


def _unpicklable():
    return lambda: None


@pytest.mark.skipif(not backend.FORK, reason="workers are forked on Linux only")
def test_forked_workers_answer_raise_and_report_their_death():
    import os
    import signal
    from concurrent.futures.process import BrokenProcessPool

    pool = backend.Forked(2)
    procs = []
    try:
        assert not pool.started
        pool.send(0, _pid_and_sum, 2, 3)
        pool.send(1, _pid_and_sum, 4, 5)
        (pid0, s0), (pid1, s1) = pool.receive(0), pool.receive(1)
        assert (s0, s1) == (5, 9) and pool.started
        assert len({pid0, pid1, os.getpid()}) == 3  # two processes, neither this one
        procs = list(pool._procs)
        # a task's exception comes back as itself; the worker goes on answering
        pool.send(0, _fail, "bad input")
        with pytest.raises(ValueError, match="bad input"):
            pool.receive(0)
        pool.send(0, _unpicklable)
        with pytest.raises(RuntimeError, match="did not pickle"):
            pool.receive(0)
        pool.send(0, _pid_and_sum, 1, 1)
        assert pool.receive(0) == (pid0, 2)
        # a worker killed in the middle of a batch: its pipe closes, the parent is told
        os.kill(pid1, signal.SIGKILL)
        pool._procs[1].join(10)
        with pytest.raises(BrokenProcessPool, match="worker process died"):
            pool.send(1, _pid_and_sum, 1, 1)
            pool.receive(1)
    finally:
        pool.close()
    assert not pool.started and not any(p.is_alive() for p in procs)


class _TwoArgsError(Exception):
    def __init__(self, a, b):
        super().__init__(f"{a}/{b}")


def _raise_two_args():
    raise _TwoArgsError(1, 2)


@pytest.mark.skipif(not backend.FORK, reason="workers are forked on Linux only")
def test_a_worker_exception_comes_with_its_traceback():
    pool = backend.Forked(1)
    try:
        pool.send(0, _fail, "bad input")
        with pytest.raises(ValueError, match="bad input") as info:
            pool.receive(0)
        cause = info.value.__cause__
        assert isinstance(cause, backend.InWorkerError) and "in _fail" in str(cause)
        # one that pickles but would not unpickle here arrives as what it was, in words
        # (or as itself, where a library makes such exceptions unpickle: tblib, which Dask's
        # distributed installs, does)
        pool.send(0, _raise_two_args)
        with pytest.raises((RuntimeError, _TwoArgsError), match="1/2") as info:
            pool.receive(0)
        assert isinstance(info.value, _TwoArgsError) or "_TwoArgsError: 1/2" in str(info.value)
    finally:
        pool.close()


def test_threads_that_simulate_at_once_take_turns():
    # one pool of workers per process, one pipe per worker: two threads scoring batches at
    # once must not read each other's answers (bit for bit against one process, as above)
    import threading

    rng = np.random.default_rng(4)
    Ks = [
        np.column_stack(
            [10 ** rng.uniform(3, 5, 256), rng.uniform(5, 80, 256), rng.uniform(0, 8, 256)]
        )
        for _ in range(2)
    ]
    sc = Scenario("1", 10.0, 0.01, setpoint=constant(0.05))
    refs = [simulate(LOOP, sc, PID(), K)["ise"] for K in Ks]
    wrong: list[str] = []

    def run(i):
        for _ in range(8):
            try:
                got = simulate(LOOP, sc, PID(), Ks[i], n_jobs=2)["ise"]
                if not np.array_equal(got, refs[i]):
                    wrong.append(f"thread {i}: other numbers")
            except Exception as exc:  # noqa: BLE001  (reported by the assertion)
                wrong.append(f"thread {i}: {type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)  # (16 batches of 256 take about 2 s)
    assert not any(t.is_alive() for t in threads), "a thread hung waiting for its answer"
    assert not wrong, wrong[:3]
