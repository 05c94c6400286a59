from pathlib import Path

import numpy as np
import pytest

from tuning.config import load

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"


@pytest.fixture(scope="session")
def paper():
    return load(PAPER)


@pytest.fixture(scope="session")
def scenario1_responses(paper):
    """Every controller of configs/paper.toml on scenario 1, trajectories kept."""
    sc = paper.scenario("1")
    return {n: s.simulate(paper.loop, sc, trajectories=True) for n, s in paper.controllers.items()}


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
