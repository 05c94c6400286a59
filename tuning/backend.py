"""Where batches (and comparison cells) are scored: local processes, or a Dask cluster."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import joblib

from tuning.errors import ConfigError

BACKENDS = ("loky", "dask")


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
