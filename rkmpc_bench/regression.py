"""The (ridge) least-squares regression that fits a Koopman model's learned rows.

Every transition of a dataset gives a regressor ``z_i = [Psi_i; u_i]`` and a
target ``y_i = x_{i+1}``; the coefficients ``W = [A_data B_data]`` minimise
``sum_i ||y_i - W z_i||^2 + lambda ||W||_F^2``. The functions here are the
steps of :meth:`rkmpc_bench.koopman.KoopmanModel.fit` (which documents the
problem in full): :func:`lifted_transitions` builds regressors and targets,
:func:`ridge_least_squares` solves for ``W`` and
:func:`regularised_condition_number` reports the conditioning of the
regression. :func:`check_ridge` validates the ridge weight.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["check_ridge", "lifted_transitions", "ridge_least_squares", "regularised_condition_number"]


def check_ridge(value) -> float:
    """The ridge weight ``lambda`` as a finite float ``>= 0``, or a ``ValueError``."""
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"ridge: expected a nonnegative number, got {value!r}") from None
    if not np.isfinite(r) or r < 0.0:
        raise ValueError(f"ridge: must be a finite number >= 0, got {value!r}")
    return r


def lifted_transitions(dataset, lifting) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Regressors and targets of every transition of ``dataset``, each trajectory lifted on its own.

    Each trajectory goes through :meth:`~rkmpc_bench.lifting.HankelLifting.lift_trajectory`,
    so no window straddles two trajectories.

    Returns
    -------
    psi : ndarray, shape (N_D, N)
        Lifted states ``Psi_i``.
    u : ndarray, shape (N_D, m)
        Inputs ``u_i``.
    x_next : ndarray, shape (N_D, n)
        Next states ``x_{i+1}``, the regression targets.
    ids : ndarray of int, shape (N_D,)
        Index of the trajectory each point comes from.
    """
    n, m = lifting.n, lifting.m
    psis, us, nexts, ids = [], [], [], []
    for k, tr in enumerate(dataset.trajectories):
        states = np.asarray(tr.states, dtype=float)
        actions = np.asarray(tr.actions, dtype=float)
        if states.ndim != 2 or states.shape[1] != n:
            raise ValueError(
                f"dataset.trajectories[{k}].states: expected {n} columns, got shape {states.shape}"
            )
        if actions.size and (actions.ndim != 2 or actions.shape[1] != m):
            raise ValueError(
                f"dataset.trajectories[{k}].actions: expected {m} columns, got shape {actions.shape}"
            )
        P, U, Pn = lifting.lift_trajectory(states, actions.reshape(-1, m))
        psis.append(P)
        us.append(U)
        nexts.append(Pn[:, :n])
        ids.append(np.full(P.shape[0], k, dtype=int))
    psi = np.vstack(psis)
    u = np.vstack(us)
    x_next = np.vstack(nexts)
    if psi.shape[0] == 0:
        raise ValueError("dataset: contains no transitions (N_D = 0)")
    return psi, u, x_next, np.concatenate(ids)


def ridge_least_squares(Z: np.ndarray, Y: np.ndarray, ridge: float) -> tuple[np.ndarray, int]:
    """``(W, rank)``: ``W`` minimises ``||Y^T - W Z^T||_F^2 + ridge ||W||_F^2`` (rows of ``Z`` are the ``z_i^T``).

    Neither the normal equations nor an inverse are formed: ``W^T`` is the
    least-squares solution of the augmented system
    ``[Z; sqrt(ridge) I] W^T = [Y; 0]`` (``scipy.linalg.lstsq``, SVD driver
    ``gelsd``), singular values below ``eps * max(shape)`` times the largest
    being treated as zero; with ``ridge = 0`` and a rank-deficient ``Z`` this
    is the minimum-Frobenius-norm solution. ``rank`` is the numerical rank of
    the (augmented) regressor.
    """
    p = Z.shape[1]
    if ridge > 0.0:
        Zs = np.vstack([Z, np.sqrt(ridge) * np.eye(p)])
        Ys = np.vstack([Y, np.zeros((p, Y.shape[1]))])
    else:
        Zs, Ys = Z, Y
    cond = np.finfo(float).eps * max(Zs.shape)
    Wt, _, rank, _ = scipy.linalg.lstsq(Zs, Ys, cond=cond, lapack_driver="gelsd")
    return Wt.T, int(rank)


def regularised_condition_number(Z: np.ndarray, ridge: float) -> float:
    """2-norm condition number of ``Z^T Z + ridge I`` (the paper's ``Z Z^T + ridge I``); ``inf`` if singular."""
    p = Z.shape[1]
    # eigenvalues of Z Z^T + ridge I (paper's column convention) from the SVD of Z
    sv = np.zeros(p)
    s = scipy.linalg.svdvals(Z)
    sv[: s.size] = s
    lo, hi = sv.min() ** 2 + ridge, sv.max() ** 2 + ridge
    return float(hi / lo) if lo > 0.0 else float("inf")
