"""A toy two-state pendulum-like system and its datasets, for the tests of the controllers' parts."""
from __future__ import annotations

import numpy as np

from rkmpc_bench import Task, box_polytope
from rkmpc_bench.data import Dataset, Trajectory


def toy_step(x, u):
    """``x+ = [x_0 + 0.1 x_1, x_1 - 0.1 sin(x_0) + 0.1 u]``."""
    return np.array([x[0] + 0.1 * x[1], x[1] - 0.1 * np.sin(x[0]) + 0.1 * u[0]])


def toy_task() -> Task:
    P, q = box_polytope([-5, -5], [5, 5])
    H, g = box_polytope([-1], [1])
    return Task(P, q, H, g, target=[0.0, 0.0], dt=0.1, state_names=("a", "b"), input_names=("u",))


def toy_trajectory(rng, steps: int, step=toy_step) -> Trajectory:
    """A trajectory of ``step`` under uniform random inputs from a uniform random start in ``[-1, 1]^2``."""
    x = rng.uniform(-1, 1, 2)
    xs, us = [x], []
    for _ in range(steps):
        u = rng.uniform(-1, 1, 1)
        x = step(x, u)
        xs.append(x)
        us.append(u)
    return Trajectory(np.array(xs), np.array(us))


def toy_dataset(rng, n_traj: int = 5, steps: int = 6, step=toy_step, task: Task | None = None) -> Dataset:
    """``n_traj`` trajectories of :func:`toy_trajectory` with the task ``task`` (default :func:`toy_task`)."""
    return Dataset(tuple(toy_trajectory(rng, steps, step) for _ in range(n_traj)), task or toy_task())
