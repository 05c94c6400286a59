"""Where batches (and comparison cells) are scored: local processes, or a Dask cluster.

A batch split over ``--jobs`` processes is scored by this process and ``n − 1`` workers. On
Linux the workers are forked from this process (`local_pool`, `Forked`): they start with its
modules imported and its kernels loaded, in milliseconds. A fresh worker interpreter (loky's,
the only kind elsewhere) first spends about 0.8 s of a core importing NumPy, SciPy and numba
and loading the kernels, a fifth of a whole 20,000-candidate tuning run on two cores. The
chunks of a batch follow the speeds the processes showed on the batches before (`split`).
"""

from __future__ import annotations

import hashlib
import multiprocessing
import pickle
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, nullcontext
from typing import Any

import joblib
import numpy as np
from numpy.typing import NDArray

from tuning.errors import ConfigError

BACKENDS = ("loky", "dask")

#: whether worker processes are forked from this one (`local_pool`); elsewhere loky's
#: fresh interpreters (fork is unsafe on macOS and absent on Windows)
FORK = sys.platform.startswith("linux")

#: the pools of forked workers of this process, by number of workers
_POOLS: dict[int, Forked] = {}

#: in a worker: the arguments of recent calls, unpickled, by the digest of their pickle
_ARGS: dict[bytes, tuple] = {}

#: most argument sets a worker keeps (one per loop, scenario and controller in use)
ARGS_KEPT = 4

#: True in a worker forked by `local_pool` (it ignores Ctrl-C; its parent ends it)
IN_FORKED_WORKER = False

#: how fast a worker scores candidates relative to this process, per number of chunks of a
#: batch, as measured on the batches before (`measured`); absent until measured
_SPEED: dict[int, float] = {}

#: the range a measured relative speed is kept in (a worker that seemed stalled or very fast
#: on one batch still gets a share of the next)
SPEED_RANGE = (0.25, 4.0)

#: weight of the newest batch in the running estimate of the relative speed
SPEED_WEIGHT = 0.5

#: the grain of the split of a large batch, candidates: the linear kernel's narrow block
#: (`tuning._kernel.spans`), so that no chunk pads a block with idle lanes
GRAIN = 16


def _forked_worker() -> None:
    """Start-up of a forked worker: the parent alone answers signals, and owns the pools.

    Ctrl-C reaches the whole process group: the parent stops the run and ends its workers
    (`drop_local_pool`), a worker ignores it. SIGTERM ends a worker at once (the parent's
    own handler, inherited through fork, is not the worker's business).
    """
    global IN_FORKED_WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _POOLS.clear()
    IN_FORKED_WORKER = True


class InWorkerError(Exception):
    """The traceback of an exception raised in a worker, as its cause here (``--debug``)."""


class Forked:
    """``n`` worker processes forked from this one, each answering on a pipe of its own.

    A batch sends one task to each worker and reads one answer back (`send`, `receive`),
    from the calling thread, which scores its own chunk in between. No queue thread stands
    between them, as in a ProcessPoolExecutor, whose queue and feeder threads wait for the
    GIL while this thread prepares its chunk: with the executor the worker began its chunk
    1.3–2 ms after this process did, with a pipe 0.1 ms (20,000 candidates in batches of
    1,024 are 20 such waits). The workers are forked at the first `send`. A worker that
    died is found when its pipe closes: `receive` (or `send`) raises BrokenProcessPool.
    One batch at a time: a thread holds `lock` from its first `send` to its last
    `receive` (threads of one process that simulate at once take turns).
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.lock = threading.Lock()
        self.closed = False
        self._procs: list[multiprocessing.process.BaseProcess] = []
        self._conns: list[Any] = []

    @property
    def started(self) -> bool:
        """Whether the workers have been forked."""
        return bool(self._procs)

    def _start(self) -> None:
        ctx = multiprocessing.get_context("fork")
        with warnings.catch_warnings():
            # Python 3.12 warns of forking with threads; this process's threads then are
            # BLAS's idle pool and finished kernel threads: none holds a lock a worker takes
            warnings.filterwarnings("ignore", message=".*fork", category=DeprecationWarning)
            for _ in range(self.n):
                here, there = ctx.Pipe()
                # the worker closes every parent end it inherits (of every pool of this
                # process, its own included): each pipe sees EOF when its holder goes
                ends = [c for pool in _POOLS.values() for c in pool._conns]
                ends += [c for c in self._conns if c not in ends] + [here]
                proc = ctx.Process(target=_serve, args=(there, ends), daemon=True)
                proc.start()
                there.close()  # the worker's end lives in the worker alone: EOF at its death
                self._procs.append(proc)
                self._conns.append(here)

    def send(self, j: int, fn: Callable[..., Any], *args: Any) -> None:
        """Give worker ``j`` the task ``fn(*args)`` (pickled; forks the workers first)."""
        if self.closed:  # another thread's batch ended this pool: its workers are gone
            raise BrokenProcessPool("the worker processes were ended")
        if not self._procs:
            self._start()
        blob = pickle.dumps((fn, args), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            self._conns[j].send_bytes(blob)
        except OSError:
            raise BrokenProcessPool(self._died(j)) from None

    def receive(self, j: int) -> Any:
        """The answer of worker ``j`` to its task; the task's exception is raised here."""
        try:
            ok, value, trace = pickle.loads(self._conns[j].recv_bytes())
        except (EOFError, OSError):
            raise BrokenProcessPool(self._died(j)) from None
        if not ok:
            raise value from InWorkerError(trace)
        return value

    def _died(self, j: int) -> str:
        code = self._procs[j].exitcode if j < len(self._procs) else None
        how = f" (exit code {code})" if code is not None else ""
        return f"a worker process died{how}"

    def close(self) -> None:
        """End the workers (at once: one may be in the middle of a long chunk)."""
        self.closed = True
        for proc in self._procs:
            if proc.is_alive():
                proc.terminate()
        for conn in self._conns:
            conn.close()
        for proc in self._procs:
            proc.join(1.0)
        self._procs, self._conns = [], []


def _serve(conn: Any, inherited: list[Any]) -> None:
    """A forked worker: answer the tasks of its pipe until the parent closes it."""
    _forked_worker()
    for c in inherited:
        c.close()
    while True:
        try:
            fn, args = pickle.loads(conn.recv_bytes())
        except (EOFError, OSError):
            return
        try:
            answer = (True, fn(*args), "")
        except BaseException as exc:  # noqa: BLE001  (raised again in the parent)
            answer = (False, _portable(exc), traceback.format_exc())
        try:
            blob = pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001  (an answer that does not pickle)
            failed = RuntimeError(f"a worker's answer did not pickle: {exc}")
            blob = pickle.dumps((False, failed, traceback.format_exc()))
        try:
            conn.send_bytes(blob)
        except OSError:  # the parent is gone (killed): nobody to answer
            return


def _portable(exc: BaseException) -> BaseException:
    """``exc``, or a RuntimeError saying what it was when it would not unpickle in the parent.

    (An exception whose ``__init__`` takes other arguments than its ``args`` pickles but
    does not unpickle: the parent would see a TypeError of pickle's instead of it.)
    """
    try:
        pickle.loads(pickle.dumps(exc, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception:  # noqa: BLE001  (whatever the round trip raises)
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


class Pooled:
    """The `Forked` interface over an executor (loky's reusable one, where fork is not used)."""

    def __init__(self, executor: Executor) -> None:
        self.executor = executor
        self.lock = nullcontext()  # (a Pooled lives for one batch, in one thread)
        self._futures: dict[int, Any] = {}

    @property
    def started(self) -> bool:
        """Always: the executor was warmed up before it is used (`tuning.simulation`)."""
        return True

    def send(self, j: int, fn: Callable[..., Any], *args: Any) -> None:
        """Submit ``fn(*args)`` as the task of chunk ``j``."""
        self._futures[j] = self.executor.submit(fn, *args)

    def receive(self, j: int) -> Any:
        """The result of chunk ``j``'s task."""
        return self._futures.pop(j).result()

    def cancel(self) -> None:
        """Cancel the tasks not yet started."""
        for f in self._futures.values():
            f.cancel()
        self._futures.clear()


def local_pool(n: int) -> Forked | None:
    """``n`` worker processes forked from this one, or None where they are not (`FORK`).

    The pool is made once per process and kept; its workers are forked at its first task.
    A pool whose worker died is broken: `drop_local_pool` it, and the next call forks new
    workers.
    """
    if not FORK:
        return None
    pool = _POOLS.get(n)
    if pool is None:
        pool = _POOLS[n] = Forked(n)
    return pool


def split(S: int, n: int) -> list[NDArray[np.intp]]:
    """The indices of a batch of ``S`` candidates in ``n`` chunks: this process's first.

    The workers' chunks are equal, and this process's chunk is sized so that it finishes
    with them at the speeds `measured` on earlier batches: the processes of one machine do
    not score equally fast (on a 2-core VM this process was, in some runs, 1.6× as slow as
    its worker for the whole run; a laptop's efficiency cores are slower than its
    performance cores), and a batch waits for its slowest chunk. The boundaries fall on
    multiples of `GRAIN`, so that the kernel steps whole blocks, and each lane's numbers do
    not depend on its chunk: the split changes only the speed. A batch under
    ``4·n·GRAIN`` candidates, or one before any speed is measured, is split equally.
    """
    speed = _SPEED.get(n)
    if n <= 1 or speed is None or S < 4 * n * GRAIN:
        return np.array_split(np.arange(S), max(1, min(n, S)))
    here = int(round(S / (1.0 + (n - 1) * speed) / GRAIN)) * GRAIN
    # each worker keeps at least a grain, and so does this process
    here = min(max(here, GRAIN), S - (n - 1) * GRAIN)
    each = (S - here) / (n - 1)
    cuts = [here + int(round(k * each / GRAIN)) * GRAIN for k in range(1, n - 1)]
    return np.split(np.arange(S), [here, *cuts])


def measured(n: int, sizes: list[int], seconds: list[float]) -> None:
    """Record how long the ``n`` chunks of a batch took where they were scored, s.

    ``sizes[0]`` and ``seconds[0]`` are this process's chunk, the others the workers' (their
    own time for it, `call_packed`; a task's transfer through a `Forked` pipe takes about
    0.1 ms). The workers' mean rate over this process's, clipped to `SPEED_RANGE`, updates
    the running estimate `split` uses.
    """
    if len(sizes) != n or min(seconds) <= 0.0 or min(sizes) <= 0:
        return
    rates = [k / t for k, t in zip(sizes, seconds, strict=True)]
    ratio = float(np.clip(np.mean(rates[1:]) / rates[0], *SPEED_RANGE))
    old = _SPEED.get(n)
    _SPEED[n] = ratio if old is None else (1.0 - SPEED_WEIGHT) * old + SPEED_WEIGHT * ratio


def drop_local_pool(n: int, pool: object = None) -> None:
    """End the forked workers of the pool of ``n`` (if any) and forget it.

    With ``pool``: only if it is still the pool of ``n`` (not one another thread made since).
    """
    if pool is not None and _POOLS.get(n) is not pool:
        return
    _SPEED.pop(n + 1, None)
    found = _POOLS.pop(n, None)
    if found is not None:
        found.close()


def packed(args: tuple) -> tuple[bytes, bytes]:
    """``(digest, pickle)`` of the arguments every chunk of a batch shares, for `unpacked`."""
    blob = pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL)
    return hashlib.blake2b(blob, digest_size=16).digest(), blob


def call_packed(fn: Callable[..., Any], key: bytes, blob: bytes, *rest: Any) -> tuple[Any, float]:
    """In a worker: ``fn(*args, *rest)`` and its time there, s (for `measured`).

    ``args`` is unpickled from ``blob`` once per ``key``: the loop, scenario and controller
    are the same for every chunk of a run, and unpickled once they keep what they computed
    (the scenario's samples, the loop's matrices) from one chunk to the next instead of
    recomputing it for each (about 2 ms a chunk).
    """
    t0 = time.perf_counter()
    args = _ARGS.get(key)
    if args is None:
        args = pickle.loads(blob)
        while len(_ARGS) >= ARGS_KEPT:
            _ARGS.pop(next(iter(_ARGS)))
        _ARGS[key] = args
    return fn(*args, *rest), time.perf_counter() - t0


@contextmanager
def use_backend(name: str = "loky", scheduler: str | None = None) -> Iterator[int | None]:
    """Score joblib work on ``name`` for the duration of the block.

    Parameters
    ----------
    name : {"loky", "dask"}
        ``"loky"``: worker processes on this machine (the default). ``"dask"``: the workers
        of an existing Dask cluster, through joblib's Dask backend (``pip install
        'tuning[dask]'``).
    scheduler : str, optional
        Address of the Dask scheduler, e.g. ``tcp://10.0.0.5:8786`` (required for dask).

    Yields
    ------
    int or None
        The cluster's number of worker threads (dask), or None (loky).
    """
    if name not in BACKENDS:
        raise ConfigError(f"--backend must be one of {', '.join(BACKENDS)} (got {name!r})")
    if name == "loky":
        if scheduler:
            raise ConfigError("--scheduler goes with --backend dask")
        yield None
        return
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            "--backend dask needs dask.distributed: pip install 'tuning[dask]'"
        ) from None
    if not scheduler:
        raise ConfigError("--backend dask needs --scheduler ADDRESS (e.g. tcp://127.0.0.1:8786)")
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler!r}: cannot connect: {exc}") from None
    try:
        threads = sum(client.nthreads().values())
        with joblib.parallel_config(backend="dask"):
            yield max(1, threads)
    finally:
        client.close()
