"""Tube validity on the true system: does a plan's back-off hold where the true system goes?

A tube MPC plans states ``xhat_k`` (``k = 0..T``) that meet the tightened
constraints ``p_i' xhat_k + Gamma_{i,k} <= q_i`` (the back-offs ``Gamma`` of
(12)). Its claim is that the true state under the plan's inputs stays within
the back-off of the plan along every constraint row:

    p_i' (x_k - xhat_k) <= Gamma_{i,k}        for every row i and k = 1..T,     (*)

which, with the tightened constraint, gives ``p_i' x_k <= q_i``. The closed
loop cannot test (*) beyond ``k = 1``: it re-plans after the first step. This
module tests it honestly: from the *true* state at the time of the plan, it
rolls the env's true model (:class:`rkmpc_bench.true_model.TrueModel`) forward
open loop with the plan's inputs and checks (*) at every ``k``, row by row.

Only plans that claim a tube are checked: a plan whose back-offs are all zero
(a nominal MPC, or a fallback layer without the tube) claims nothing. Under
measurement noise the plan starts from the observation while the roll starts
from the true state, so the measurement error is part of the deviation, as it
is on the real system. With an approximate model (``model.exact`` false, e.g.
the quadrotor's rigid-body model standing in for pybullet) the check is only
as good as that model; the tables record ``model_exact``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TubeCheck", "check_plan", "claims_tube", "TUBE_TOL"]

#: Absolute slack of (*) (round-off of the solvers' back-offs).
TUBE_TOL = 1e-9


@dataclass(frozen=True)
class TubeCheck:
    """The open-loop check of one plan.

    Attributes
    ----------
    true_states : ndarray (T + 1, n)
        The true model's states under the plan's inputs from the true state.
    inside : ndarray of bool (T,)
        Whether (*) holds for every row at ``k = 1..T``.
    worst_ratio : float
        ``max_{i,k} p_i'(x_k - xhat_k) / Gamma_{i,k}`` over the rows with a
        positive back-off (``<= 1`` everywhere: the tube held); ``inf`` when a
        row with zero back-off deviates outward; NaN when nothing was compared.
    """

    true_states: np.ndarray
    inside: np.ndarray
    worst_ratio: float

    @property
    def valid(self) -> bool:
        """Whether the plan's tube held at every ``k``."""
        return bool(np.all(self.inside))


def claims_tube(backoffs) -> bool:
    """Whether a plan's back-offs claim a tube (any positive back-off at ``k >= 1``)."""
    if backoffs is None:
        return False
    B = np.asarray(backoffs, dtype=float)
    return B.ndim == 2 and B.shape[0] > 1 and bool(np.any(B[1:] > 0))


def check_plan(model, P, x_true, planned_states, planned_inputs, backoffs, k0: int) -> TubeCheck:
    """Check (*) for one plan (see the module docstring).

    Parameters
    ----------
    model : TrueModel
        The env's true model.
    P : ndarray (n_s, n)
        Constraint rows of the task's ``P x <= q``.
    x_true : ndarray (n,)
        True state at the time of the plan.
    planned_states : ndarray (T + 1, n)
        The plan's states ``xhat_0..xhat_T``.
    planned_inputs : ndarray (T, m)
        The plan's actions.
    backoffs : ndarray (T + 1, n_s)
        ``Gamma_{i,k}``.
    k0 : int
        Control-step index of the plan (for time-varying stage parameters).
    """
    Xhat = np.asarray(planned_states, dtype=float)
    U = np.asarray(planned_inputs, dtype=float).reshape(-1, model.m)
    G = np.asarray(backoffs, dtype=float)
    T = min(U.shape[0], Xhat.shape[0] - 1, G.shape[0] - 1)
    X = model.rollout(x_true, U[:T], int(k0))
    dev = (X[1:] - Xhat[1:T + 1]) @ np.asarray(P, dtype=float).T          # (T, n_s): p_i'(x_k - xhat_k)
    gam = G[1:T + 1]
    with np.errstate(invalid="ignore"):
        inside = np.all(dev <= gam + TUBE_TOL, axis=1) & np.all(np.isfinite(dev), axis=1)
        pos = gam > 0
        ratios = dev[pos] / gam[pos]
        worst = float(np.max(ratios)) if ratios.size else float("nan")
        zero_out = np.any((~pos) & (dev > TUBE_TOL))
    if zero_out:
        worst = float("inf")
    if not np.all(np.isfinite(dev)):
        worst = float("inf")
    return TubeCheck(true_states=X, inside=inside, worst_ratio=worst)
