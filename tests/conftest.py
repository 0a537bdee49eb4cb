"""Shared fixtures: small experiments that run in seconds."""
from __future__ import annotations

import copy

import pytest

TINY = {
    "name": "tiny",
    "env": {"id": "rkmpc_bench/Duffing-v0"},
    "episode_steps": 12,
    "seeds": [0, 1],
    "data": {"trajectories": 5, "steps": 6},
    "controller_defaults": {"d_x": 3, "d_u": 3, "horizon": 10, "Q": [1.0, 1.0], "R": 0.01, "history": "zeros"},
    "scenarios": [
        {"name": "case1", "initial_state": [0.5, 0.0], "target": [-1.25, 0.0]},
        {"name": "case2", "initial_state": [-0.5, -2.0], "target": [0.0, 0.0]},
    ],
    "controllers": [{"name": "nominal-kmpc"}, {"name": "rkmpc-paper"}],
}


@pytest.fixture
def tiny_config():
    """A fresh copy of a tiny two-case, two-controller Duffing config (raw mapping)."""
    return copy.deepcopy(TINY)


@pytest.fixture(autouse=True, scope="session")
def _certificate_cache(tmp_path_factory):
    """Scenario certificates of the test session go to a fresh cache, never the user's."""
    import os

    old = os.environ.get("RKMPC_BENCH_CACHE")
    os.environ["RKMPC_BENCH_CACHE"] = str(tmp_path_factory.mktemp("certificates"))
    yield
    if old is None:
        os.environ.pop("RKMPC_BENCH_CACHE", None)
    else:
        os.environ["RKMPC_BENCH_CACHE"] = old
