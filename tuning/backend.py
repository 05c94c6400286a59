"""Where batches (and comparison cells) are scored: local processes, or a Dask cluster.

A batch split over ``--jobs`` processes is scored by this process and ``n − 1`` workers. On
Linux the workers are forked from this process (`local_pool`): they start with its modules
imported and its kernels loaded, in milliseconds. A fresh worker interpreter (loky's, the
only kind elsewhere) first spends about 0.8 s of a core importing NumPy, SciPy and numba and
loading the kernels, a fifth of a whole 20,000-candidate tuning run on two cores.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import pickle
import signal
import sys
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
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
_POOLS: dict[int, ProcessPoolExecutor] = {}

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


def local_pool(n: int) -> ProcessPoolExecutor | None:
    """``n`` worker processes forked from this one, or None where they are not (`FORK`).

    The pool is made once per process and kept; its workers are forked at its first task,
    from the calling thread. A pool whose worker died is broken: `drop_local_pool` it, and
    the next call forks new workers.
    """
    if not FORK:
        return None
    pool = _POOLS.get(n)
    if pool is None:
        pool = ProcessPoolExecutor(
            n, mp_context=multiprocessing.get_context("fork"), initializer=_forked_worker
        )
        _POOLS[n] = pool
    return pool


def started(pool: Executor) -> bool:
    """Whether the worker processes of a pool of `local_pool` have been forked yet."""
    return bool(getattr(pool, "_processes", None))


def submit(pool: Executor, fn: Callable[..., Any], *args: Any) -> Any:
    """``pool.submit(fn, *args)``, without Python 3.12's warning about forking with threads.

    The threads of this process at that moment are BLAS's idle pool (every batch runs with
    one BLAS thread, `tuning.simulation._simulate_serial`) and a pool's own helper threads:
    none holds a lock a forked worker takes.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*fork", category=DeprecationWarning)
        return pool.submit(fn, *args)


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

    ``sizes[0]`` and ``seconds[0]`` are this process's chunk, the others the workers': from
    the submission of the chunk to its result's return, the transfers included, so that
    this process's chunk comes out as long as a worker's round trip. The workers' mean rate
    over this process's, clipped to `SPEED_RANGE`, updates the running estimate `split`
    uses.
    """
    if len(sizes) != n or min(seconds) <= 0.0 or min(sizes) <= 0:
        return
    rates = [k / t for k, t in zip(sizes, seconds, strict=True)]
    ratio = float(np.clip(np.mean(rates[1:]) / rates[0], *SPEED_RANGE))
    old = _SPEED.get(n)
    _SPEED[n] = ratio if old is None else (1.0 - SPEED_WEIGHT) * old + SPEED_WEIGHT * ratio


def drop_local_pool(n: int) -> None:
    """End the forked workers of the pool of ``n`` (if any) and forget it."""
    _SPEED.pop(n + 1, None)
    pool = _POOLS.pop(n, None)
    if pool is None:
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()


def packed(args: tuple) -> tuple[bytes, bytes]:
    """``(digest, pickle)`` of the arguments every chunk of a batch shares, for `unpacked`."""
    blob = pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL)
    return hashlib.blake2b(blob, digest_size=16).digest(), blob


def call_packed(fn: Callable[..., Any], key: bytes, blob: bytes, *rest: Any) -> Any:
    """In a worker: ``fn(*args, *rest)`` with ``args`` unpickled from ``blob`` once per ``key``.

    The loop, scenario and controller are the same for every chunk of a run: unpickled once,
    they keep what they computed (the scenario's samples, the loop's matrices) from one chunk
    to the next instead of recomputing it for each (about 2 ms a chunk).
    """
    args = _ARGS.get(key)
    if args is None:
        args = pickle.loads(blob)
        while len(_ARGS) >= ARGS_KEPT:
            _ARGS.pop(next(iter(_ARGS)))
        _ARGS[key] = args
    return fn(*args, *rest)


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
