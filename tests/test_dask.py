"""Scoring on a Dask cluster (a LocalCluster on loopback) gives the same results as locally."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import PAPER

distributed = pytest.importorskip("distributed")

ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).parent))
SHORT = ["--set", "scenarios.1.horizon=60.0", "--json"]


def cli(*args):
    r = subprocess.run(
        [sys.executable, "-m", "tuning.cli", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def scheduler():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


@pytest.mark.slow
def test_tune_on_dask_equals_local(scheduler):
    args = [
        "tune",
        str(PAPER),
        "--tuner",
        "random",
        "--budget",
        "1024",
        "--set",
        "tuners.random.batch=512",
        "--seed",
        "3",
        *SHORT,
    ]
    local = cli(*args)
    remote = cli(*args, "--backend", "dask", "--scheduler", scheduler)
    # same machine, same code, one BLAS thread on both sides (the simulator pins it): the same
    # floating-point operations, so equality holds on any CPU
    assert remote["gains"] == local["gains"] and remote["cost"] == local["cost"]


@pytest.mark.slow
def test_compare_cells_on_dask_equal_local(scheduler):
    args = [
        "compare",
        str(PAPER),
        "--tuners",
        "random",
        "de",
        "--seeds",
        "2",
        "--budget",
        "100",
        "--set",
        "tuners.de.popsize=4",
        *SHORT,
    ]
    local = cli(*args, "--jobs", "1")
    remote = cli(*args, "--backend", "dask", "--scheduler", scheduler)
    for t in ("random", "de"):
        a, b = local["summary"][0]["tuners"][t], remote["summary"][0]["tuners"][t]
        assert a["cost_median"] == b["cost_median"] and a["best_gains"] == b["best_gains"]


def test_bad_backend_flags():
    for extra, msg in (
        (["--backend", "ray"], "--backend must be one of"),
        (["--backend", "dask"], "needs --scheduler"),
        (["--scheduler", "tcp://127.0.0.1:1"], "goes with --backend dask"),
        (["--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"], "cannot connect"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "tuning.cli", "tune", str(PAPER), "--budget", "4", *extra],
            capture_output=True,
            text=True,
            env=ENV,
            timeout=120,
        )
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
