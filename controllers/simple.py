"""Trivial reference controllers (sanity baselines for the runner and tables)."""
from __future__ import annotations

import numpy as np

from .base import Controller, StepStats
from .mpc import chebyshev_center

__all__ = ["ZeroInput"]


class ZeroInput(Controller):
    """Applies one constant input at every step: the Chebyshev centre of the input set ``H u <= g``.

    The input is computed at ``reset`` by :func:`~rkmpc_bench.controllers.mpc.chebyshev_center`,
    the centre of the largest ball inside the input set as the LP solver
    (HiGHS) returns it. For a box with equal side lengths that is the box's
    centre (``0`` for ``[-a, a]^m``); every env shipped with the suite has
    such a box (a 1-D input, or the quadrotor's ``[-1, 1]^4``). For a box with unequal sides the largest ball is not unique and the
    point returned need not be the box's centre: for ``[-1, 1] x [-5, 5]``
    it is ``(0, 4)``. The controller learns nothing and uses no feedback:
    it shows the system under a constant input.
    """

    name = "zero"

    def fit(self, dataset) -> "ZeroInput":
        return self

    def reset(self, obs, task) -> None:
        self.u_ = chebyshev_center(task.H, task.g)

    def act(self, obs) -> np.ndarray:
        self.last_stats = StepStats(solver_time_s=0.0, status="optimal")
        return self.u_.copy()
