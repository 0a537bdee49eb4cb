"""Hankel Koopman model of the paper (Sec. II-A): the model, its predictions, steady states and model selection.

The lifted state ``Psi_t`` is the window of delayed measurements of
:mod:`rkmpc_bench.lifting`, and the model (2a)-(2b) is

.. math::

    \\Psi_{t+1} = A \\Psi_t + B u_t + E\\, \\epsilon_x(\\Psi_t, u_t), \\qquad
    A = \\begin{bmatrix} A_{data} \\\\ A_{fixed} \\end{bmatrix},\\
    B = \\begin{bmatrix} B_{data} \\\\ B_{fixed} \\end{bmatrix},\\
    x_t = C \\Psi_t,

with ``E = [I_n; 0]`` the direction in which the model error enters. Only the
first ``n`` rows (``A_data``, ``B_data``) are learned; the remaining rows only
shift the history and are known exactly.

Contents
--------
:class:`KoopmanModel`
    Least-squares fit of ``(A_data, B_data)`` on a :class:`~rkmpc_bench.data.Dataset`,
    prediction, steady states, training errors (5) and the Lipschitz estimate (9).
:func:`steady_state`, :func:`prediction_matrix`, :func:`free_response`
    The lifted steady state of a model and the condensed predictions of the
    lifted linear model.
:func:`select_ridge`, :func:`validated_lipschitz`, :func:`heldout_prediction_errors`
    Model selection and leave-one-trajectory-out validation (used by the sound
    RK-MPC).

The parts the model is built from live in their own modules and are
re-exported here, so ``from rkmpc_bench.koopman import X`` works for all of
them: :mod:`rkmpc_bench.lifting` (:class:`HankelLifting`,
``HISTORY_OPTIONS``), :mod:`rkmpc_bench.regression` (the least-squares fit)
and :mod:`rkmpc_bench.lipschitz` (:func:`lipschitz_lower_bound`,
:class:`LipschitzPool`).

Where this module departs from the printed paper
------------------------------------------------
The departures of the lifting (ERRATA 1, 2) are listed in
:mod:`rkmpc_bench.lifting`, that of (9) (ERRATA 8) in :mod:`rkmpc_bench.lipschitz`.

* ERRATA 9 -- the lifted equilibrium of a steady state ``(x_st, u_st)`` is
  ``Psi_st = [x_st, ..., x_st, u_st, ..., u_st]``; see
  :meth:`KoopmanModel.steady_input`.
* ERRATA 15 -- the intersection in (8) runs over the ``N_D`` training points
  ``i = 1..N_D``; the arrays here are indexed ``0..N_D-1``.
"""
from __future__ import annotations

import numpy as np

from .data import Dataset
from .lifting import HISTORY_OPTIONS, HankelLifting, check_history
from .lipschitz import LipschitzPool, lipschitz_lower_bound
from .regression import check_ridge, lifted_transitions, regularised_condition_number, ridge_least_squares
from .validation import as_last_axis, as_rows, as_vector

__all__ = [
    "HankelLifting",
    "KoopmanModel",
    "NotFittedError",
    "lipschitz_lower_bound",
    "LipschitzPool",
    "HISTORY_OPTIONS",
    "steady_state",
    "prediction_matrix",
    "free_response",
    "RIDGE_GRID",
    "RIDGE_NORM_CAP",
    "RIDGE_RADIUS_CAP",
    "amplifies",
    "select_ridge",
    "validated_lipschitz",
    "heldout_prediction_errors",
]


class NotFittedError(ValueError, AttributeError):
    """Raised when a :class:`KoopmanModel` is used before :meth:`KoopmanModel.fit`."""


# ----------------------------------------------------------------------------
# steady states
# ----------------------------------------------------------------------------
def steady_state(lifting: "HankelLifting", A_data, B_data, x_st, offset=None) -> tuple[np.ndarray, np.ndarray, float]:
    """Lifted steady state of a model, optionally with a constant additive error (offset-free tracking).

    Solves ``x_st = A_data Psi_st + B_data u_st + offset`` for ``u_st`` with
    ``Psi_st = [x_st, ..., x_st, u_st, ..., u_st]`` (ERRATA 9); ``offset`` is
    an estimate of the model error at the steady state (zero if ``None``).
    See :meth:`KoopmanModel.steady_input` for the block equation.

    Returns ``(psi_st, u_st, residual_norm)``.
    """
    x_st = as_vector(x_st, lifting.n, "x_st")
    n = lifting.n
    d = np.zeros(n) if offset is None else as_vector(offset, n, "offset")
    # Psi_st = Mx x_st + Mu u_st (the equilibrium is linear in both); the maps depend on the lifting only
    Mx, Mu = _equilibrium_maps(lifting)
    M = A_data @ Mu + B_data
    rhs = x_st - A_data @ (Mx @ x_st) - d
    u_st = np.linalg.lstsq(M, rhs, rcond=None)[0]
    psi_st = Mx @ x_st + Mu @ u_st
    res = x_st - A_data @ psi_st - B_data @ u_st - d
    return psi_st, u_st, float(np.linalg.norm(res))


def _equilibrium_maps(lifting: "HankelLifting") -> tuple[np.ndarray, np.ndarray]:
    """``(Mx, Mu)`` with ``lifting.equilibrium(x, u) = Mx x + Mu u``, computed once per lifting."""
    maps = lifting.__dict__.get("_equilibrium_maps")
    if maps is None:
        n, m = lifting.n, lifting.m
        Mx = np.column_stack([lifting.equilibrium(e, np.zeros(m)) for e in np.eye(n)])
        Mu = np.column_stack([lifting.equilibrium(np.zeros(n), e) for e in np.eye(m)]) if m else np.zeros((lifting.N, 0))
        maps = (Mx, Mu)
        lifting.__dict__["_equilibrium_maps"] = maps
    return maps


# ----------------------------------------------------------------------------
# Predictions of the lifted linear model (condensed MPC)
# ----------------------------------------------------------------------------
def prediction_matrix(A, B, T: int) -> np.ndarray:
    """Input-to-trajectory map of ``Psi_{t+1} = A Psi_t + B u_t`` over ``T`` steps.

    Returns ``G`` of shape ``(N (T+1), m T)`` with ``vec(Psi_0..Psi_T) =
    free + G vec(u_0..u_{T-1})`` (column-major stacking, ``Psi_t`` in rows
    ``t N : (t+1) N``): block ``(t+1, j)`` is ``A^(t-j) B`` for ``j <= t``,
    zero otherwise (block row 0 is zero: ``Psi_0`` is given). ``free`` is
    :func:`free_response`. Built by the recursion ``G_(t+1) = A G_t + B e_t'``
    (``T`` products of an ``N x N`` with an ``N x m T`` matrix).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    N, m = B.shape
    G = np.zeros((N * (T + 1), m * T))
    for t in range(T):
        rows = slice((t + 1) * N, (t + 2) * N)
        G[rows, : t * m] = A @ G[t * N:(t + 1) * N, : t * m]
        G[rows, t * m:(t + 1) * m] = B
    return G


def free_response(A, E, psi0, eps) -> np.ndarray:
    """Trajectory ``(N, T+1)`` of ``Psi_{t+1} = A Psi_t + E eps_t`` from ``psi0`` with zero input.

    With the surrogate errors ``eps`` (n, T) this is the input-free part of
    the surrogate trajectory (10); ``eps = 0`` gives the nominal free response.
    """
    A = np.asarray(A, dtype=float)
    eps = np.asarray(eps, dtype=float)
    T = eps.shape[1]
    out = np.empty((A.shape[0], T + 1))
    out[:, 0] = psi0
    Ee = np.asarray(E, dtype=float) @ eps
    for t in range(T):
        out[:, t + 1] = A @ out[:, t] + Ee[:, t]
    return out


# ----------------------------------------------------------------------------
# model
# ----------------------------------------------------------------------------
class KoopmanModel:
    """Hankel Koopman model ``(A, B, C)`` of eq. (2), fitted by (ridge) least squares.

    scikit-learn style: the constructor only stores its arguments, :meth:`fit`
    learns the attributes ending in ``_`` and returns ``self``.

    Parameters
    ----------
    lifting : HankelLifting, optional
        The lifting to use. If given, ``d_x``, ``d_u`` and ``history`` are
        ignored and the lifting's ``n``, ``m`` must match the dataset's task.
    d_x, d_u : int, default 3
        Delays, used (with ``n``, ``m`` taken from the dataset) when
        ``lifting`` is None.
    ridge : float, default 0.0
        Ridge weight ``lambda >= 0`` on the sum of squares (see :meth:`fit`).
    history : {"repeat", "zeros"}, default "repeat"
        History rule before ``t = 0`` when ``lifting`` is None (ERRATA 2).

    Attributes
    ----------
    lifting_ : HankelLifting
    A_data_ : ndarray, shape (n, N)
    B_data_ : ndarray, shape (n, m)
    A_ : ndarray, shape (N, N)
        ``[A_data_; A_fixed]``.
    B_ : ndarray, shape (N, m)
        ``[B_data_; B_fixed]``.
    C_ : ndarray, shape (n, N)
        ``[I_n 0]``.
    E_ : ndarray, shape (N, n)
        ``[I_n; 0]``, where the error enters (2a).
    psi_train_, u_train_, x_next_train_ : ndarray
        Training points, shapes (N_D, N), (N_D, m), (N_D, n).
    errors_train_ : ndarray, shape (N_D, n)
        Model errors at the training points, eq. (5).
    trajectory_ids_ : ndarray of int, shape (N_D,)
        Index of the trajectory each training point comes from.
    n_samples_ : int
        ``N_D``.
    rank_ : int
        Numerical rank of the (augmented) regressor used by the solver.
    underdetermined_ : bool
        Fewer transitions than regressors (``n_samples_ < N + m``): the data
        cannot determine the model, the fit is the minimum-norm (or ridge)
        solution. The runner records it in the episode's ``warnings`` column.
    A_norm_ : float
        ``||A_||_op`` (largest singular value). It is at least 1 whenever
        ``A_fixed`` holds an identity block (``d_x >= 1`` or ``d_u >= 2``),
        whatever the data (ERRATA 5, 12).
    spectral_radius_ : float
        Largest ``|eigenvalue|`` of ``A_``.
    condition_number_ : float
        2-norm condition number of ``Z Z^T + ridge I`` (``inf`` if singular).
    """

    def __init__(
        self,
        lifting: HankelLifting | None = None,
        d_x: int = 3,
        d_u: int = 3,
        ridge: float = 0.0,
        history: str = "repeat",
        relative: tuple = (),
    ):
        self.lifting = lifting
        self.d_x = d_x
        self.d_u = d_u
        self.ridge = ridge
        self.history = history
        self.relative = relative

    def __repr__(self) -> str:
        return (
            f"KoopmanModel(lifting={self.lifting!r}, d_x={self.d_x!r}, d_u={self.d_u!r}, "
            f"ridge={self.ridge!r}, history={self.history!r})"
        )

    # --- fitting --------------------------------------------------------
    def _resolve_lifting(self, n: int, m: int) -> HankelLifting:
        if self.lifting is None:
            return HankelLifting(n, m, self.d_x, self.d_u, check_history(self.history), tuple(self.relative))
        if not isinstance(self.lifting, HankelLifting):
            raise ValueError(f"lifting: expected a HankelLifting or None, got {self.lifting!r}")
        if self.lifting.n != n or self.lifting.m != m:
            raise ValueError(
                f"lifting: has n={self.lifting.n}, m={self.lifting.m} but the dataset has "
                f"n={n}, m={m}"
            )
        return self.lifting

    def fit(self, dataset) -> "KoopmanModel":
        """Learn ``(A_data, B_data)`` from every transition of ``dataset``.

        Each trajectory is lifted on its own (:meth:`HankelLifting.lift_trajectory`),
        giving regressors ``z_i = [Psi_i; u_i]`` (columns of ``Z``, shape
        ``(N + m, N_D)``) and targets ``y_i = x_{i+1}`` (columns of ``Y``).
        The coefficients ``W = [A_data B_data]`` minimise the sum of squares

        .. math::

            \\sum_{i=1}^{N_D} \\|y_i - W z_i\\|^2 + \\lambda \\|W\\|_F^2,
            \\qquad W = Y Z^\\top (Z Z^\\top + \\lambda I)^{-1},

        with ``lambda = ridge`` not scaled by ``N_D``. Neither the normal
        equations nor the inverse are formed: ``W^T`` is the least-squares
        solution of the augmented system ``[Z^T; sqrt(lambda) I] W^T = [Y^T; 0]``
        (:func:`rkmpc_bench.regression.ridge_least_squares`: ``scipy.linalg.lstsq``,
        SVD driver ``gelsd``). With ``ridge = 0`` and
        a rank-deficient ``Z`` (e.g. ``N_D < N + m``, or exactly linear data
        with delays) this is the minimum-Frobenius-norm least-squares
        solution, singular values below ``eps * max(N_D, N + m)`` times the
        largest being treated as zero. No feature scaling is applied.

        Parameters
        ----------
        dataset : rkmpc_bench.data.Dataset

        Returns
        -------
        self
        """
        ridge = check_ridge(self.ridge)
        if not (hasattr(dataset, "trajectories") and hasattr(dataset, "task")):
            raise ValueError(f"dataset: expected an rkmpc_bench.data.Dataset, got {type(dataset).__name__}")
        n, m = int(dataset.task.n), int(dataset.task.m)
        lifting = self._resolve_lifting(n, m)
        psi, u, x_next, ids = lifted_transitions(dataset, lifting)
        N_D, N = psi.shape

        Z = np.hstack([psi, u])  # rows z_i^T, shape (N_D, N + m)
        self.underdetermined_ = bool(N_D < Z.shape[1])
        W, rank = ridge_least_squares(Z, x_next, ridge)

        self.lifting_ = lifting
        self.A_data_ = W[:, :N].copy()
        self.B_data_ = W[:, N:].copy()
        self.A_, self.B_, self.E_ = lifting.assemble(self.A_data_, self.B_data_)
        self.C_ = lifting.C
        self.psi_train_ = psi
        self.u_train_ = u
        self.x_next_train_ = x_next
        self.trajectory_ids_ = ids
        self.errors_train_ = x_next - psi @ self.A_data_.T - u @ self.B_data_.T  # eq. (5)
        self.n_samples_ = int(N_D)
        self.rank_ = int(rank)
        self.A_norm_ = float(np.linalg.norm(self.A_, 2))
        self.spectral_radius_ = float(np.max(np.abs(np.linalg.eigvals(self.A_))))
        self.condition_number_ = regularised_condition_number(Z, ridge)
        return self

    def _check_fitted(self):
        if not hasattr(self, "A_"):
            raise NotFittedError("KoopmanModel: call fit(dataset) before using the model")

    # --- prediction -----------------------------------------------------
    def predict(self, psi, u) -> np.ndarray:
        """One nominal step of (2a) without the error: ``A Psi + B u``.

        Parameters
        ----------
        psi : array_like, shape (..., N)
        u : array_like, shape (..., m)

        Returns
        -------
        ndarray, shape (..., N)
        """
        self._check_fitted()
        psi = as_last_axis(psi, self.lifting_.N, "psi")
        u = as_last_axis(u, self.lifting_.m, "u")
        return psi @ self.A_.T + u @ self.B_.T

    def rollout(self, psi0, U) -> np.ndarray:
        """Nominal lifted trajectory ``Psi_{t+1} = A Psi_t + B u_t`` (7b).

        Parameters
        ----------
        psi0 : array_like, shape (N,)
        U : array_like, shape (T, m)
            (a 1-D array of length ``T`` is accepted when ``m = 1``).

        Returns
        -------
        ndarray, shape (T + 1, N)
            ``Psi_0 .. Psi_T``.
        """
        self._check_fitted()
        psi0 = as_vector(psi0, self.lifting_.N, "psi0")
        m = self.lifting_.m
        U = np.asarray(U, dtype=float)
        if U.ndim == 1 and m == 1:
            U = U.reshape(-1, 1)
        U = as_rows(U, m, "U") if U.size else U.reshape(0, m)
        out = np.empty((U.shape[0] + 1, psi0.size))
        out[0] = psi0
        for t in range(U.shape[0]):
            out[t + 1] = self.A_ @ out[t] + self.B_ @ U[t]
        return out

    def steady_input(self, x_st) -> tuple[np.ndarray, np.ndarray, float]:
        """Input holding ``x_st`` at rest in the model (Prop. 2; ERRATA 9).

        With ``Psi_st = [x_st, ..., x_st, u_st, ..., u_st]`` the shift rows
        hold automatically, and the data rows ``x_st = A_data Psi_st + B_data u_st``
        are linear in ``u_st``:

        .. math::

            \\Big(\\sum_{k=1}^{d_u} A_{data}^{u,k} + B_{data}\\Big) u_{st}
            = \\Big(I_n - \\sum_{k=0}^{d_x} A_{data}^{x,k}\\Big) x_{st},

        where ``A_data^{x,k}`` and ``A_data^{u,k}`` are the column blocks of
        ``A_data`` acting on ``x_{t-k}`` and ``u_{t-k}``. The least-squares
        (minimum-norm if non-unique) solution is returned.

        Returns
        -------
        psi_st : ndarray, shape (N,)
        u_st : ndarray, shape (m,)
        residual_norm : float
            ``||x_st - A_data Psi_st - B_data u_st||``; zero iff ``x_st`` is an
            exact steady state of the model.
        """
        self._check_fitted()
        return steady_state(self.lifting_, self.A_data_, self.B_data_, x_st)

    # --- training-data geometry -----------------------------------------
    def lipschitz_lower_bound(self, chunk: int = 2048, return_pair: bool = False):
        """``L_eps^-`` of eq. (9) over the training points and their errors (5).

        A **lower** bound of the true Lipschitz constant of ``eps_x``
        (ERRATA 8), not the upper bound the guarantees of Prop. 4/5 assume.
        See :func:`lipschitz_lower_bound` for the computation, ``inf`` and
        ``0.0`` cases.
        """
        self._check_fitted()
        Z = np.hstack([self.psi_train_, self.u_train_])
        return lipschitz_lower_bound(Z, self.errors_train_, chunk=chunk, return_pair=return_pair)

    def nearest_training_points(self, psi_seq, u_seq) -> np.ndarray:
        """Index of the nearest training point to each query ``[Psi; u]``.

        Nearest in the Euclidean norm of ``[Psi - Psi_i^tr; u - u_i^tr]``, the
        distance of (8) used by the surrogate selection (19). Ties go to the
        lowest index.

        Parameters
        ----------
        psi_seq : array_like, shape (k, N) or (N,)
        u_seq : array_like, shape (k, m) or (m,)

        Returns
        -------
        ndarray of int, shape (k,)
        """
        self._check_fitted()
        P = as_rows(psi_seq, self.lifting_.N, "psi_seq", allow_vector=True)
        U = as_rows(u_seq, self.lifting_.m, "u_seq", allow_vector=True)
        if P.shape[0] != U.shape[0]:
            raise ValueError(f"u_seq: expected {P.shape[0]} rows (as psi_seq), got {U.shape[0]}")
        Ztr = np.hstack([self.psi_train_, self.u_train_])
        Q = np.hstack([P, U])
        mu = Ztr.mean(axis=0)
        Ztr = Ztr - mu
        Q = Q - mu
        ztr_sq = np.einsum("ij,ij->i", Ztr, Ztr)
        q_sq = np.einsum("ij,ij->i", Q, Q)
        rows = max(1, (2048 * 2048) // max(1, Ztr.shape[0]))
        out = np.empty(Q.shape[0], dtype=int)
        for s in range(0, Q.shape[0], rows):
            q = Q[s : s + rows]
            d = q_sq[s : s + rows, None] + ztr_sq[None, :] - 2.0 * (q @ Ztr.T)
            best = np.argmin(d, axis=1)
            # Gram-trick distances are exact only up to ~eps (|q|^2 + |z|^2):
            # rows with near-ties are re-ranked from explicit differences.
            tol = 1e-9 * (q_sq[s : s + rows, None] + ztr_sq[None, :])
            near = d <= d[np.arange(d.shape[0]), best][:, None] + tol
            for r in np.flatnonzero(near.sum(axis=1) > 1):
                cand = np.flatnonzero(near[r])
                diff = Ztr[cand] - q[r]
                best[r] = cand[np.argmin(np.einsum("ij,ij->i", diff, diff))]
            out[s : s + rows] = best
        return out


# --------------------------------------------------------------------------
# Model selection and validated error bounds (used by the sound RK-MPC)
# --------------------------------------------------------------------------

#: Ridge values tried by :func:`select_ridge` (sum-of-squares scale, see ``KoopmanModel.fit``).
RIDGE_GRID = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1, 1.0)
#: ``||A||_op`` and spectral-radius caps of the ridge selection rule.
RIDGE_NORM_CAP = 1.5
RIDGE_RADIUS_CAP = 1.1


def amplifies(A: np.ndarray, norm_cap: float = RIDGE_NORM_CAP, radius_cap: float = RIDGE_RADIUS_CAP) -> bool:
    """Whether a lifted ``A`` breaks the caps of the ridge rule (see :func:`select_ridge`)."""
    return bool(np.linalg.norm(A, 2) > norm_cap or np.max(np.abs(np.linalg.eigvals(A))) > radius_cap)


def select_ridge(dataset, d_x: int, d_u: int, history: str = "repeat", grid=RIDGE_GRID,
                 norm_cap: float = RIDGE_NORM_CAP, radius_cap: float = RIDGE_RADIUS_CAP,
                 relative: tuple = ()) -> tuple[float, list[dict]]:
    """The smallest ridge on ``grid`` whose model does not amplify.

    Rule: fit a model for every ``lambda`` in ``grid`` (ascending) and return
    the first with ``||A||_op <= norm_cap`` and spectral radius
    ``<= radius_cap``; if none qualifies, the one with the smallest
    ``||A||_op``. Rationale: for a sampled continuous-time system the learned
    rows of a Hankel model are close to the shift (``x_{t+1} ~ x_t``), so
    ``||A||_op`` of the true lifted map is close to 1 (the shift rows alone give
    exactly 1, ERRATA 5); a large norm is an artefact of an ill-conditioned
    regression (30 samples, condition numbers of 1e9-1e15 here) and makes any
    error tube explode (ERRATA 12). Leave-one-trajectory-out validation does
    not detect this: the held-out trajectories of the paper's recipe start at
    the same state with the same input distribution and it picks a near-zero
    ridge (measured, ERRATA).

    Returns
    -------
    ridge : float
    table : list of dict
        ``ridge, A_norm, spectral_radius`` for every value tried.
    """
    table, best = [], None
    for lam in sorted(float(v) for v in grid):
        m = KoopmanModel(d_x=d_x, d_u=d_u, ridge=lam, history=history, relative=relative).fit(dataset)
        row = {"ridge": lam, "A_norm": m.A_norm_, "spectral_radius": m.spectral_radius_}
        table.append(row)
        if m.A_norm_ <= norm_cap and m.spectral_radius_ <= radius_cap:
            return lam, table
        if best is None or m.A_norm_ < best["A_norm"]:
            best = row
    return best["ridge"], table


def validated_lipschitz(dataset, d_x: int, d_u: int, ridge: float, history: str = "repeat",
                        relative: tuple = ()) -> float:
    """A Lipschitz estimate of ``eps_x`` validated out of sample (leave one trajectory out).

    For every trajectory ``k``: refit the model on the other trajectories, take
    the errors of that refit on the held-out transitions (out of sample) and on
    its own training transitions, and compute the ratio (9) over every pair
    (held-out, training) and (training, training). The estimate is the maximum
    over folds: the smallest constant with which each fold's training errors
    would have covered, through the ball bound (8), the errors of the
    trajectory it did not see. It is still an estimate from data (ERRATA 8,
    13): the closed loop can leave the data, which the coverage column shows.
    With a single trajectory the in-sample lower bound (9) is returned.
    """
    trajs = dataset.trajectories
    base = KoopmanModel(d_x=d_x, d_u=d_u, ridge=ridge, history=history, relative=relative).fit(dataset)
    if len(trajs) < 2:
        return float(base.lipschitz_lower_bound())
    best = 0.0
    for k in range(len(trajs)):
        rest = Dataset(tuple(t for i, t in enumerate(trajs) if i != k), dataset.task)
        fold = KoopmanModel(lifting=base.lifting_, ridge=ridge).fit(rest)
        psi, u, nxt = base.lifting_.lift_trajectory(trajs[k].states, trajs[k].actions)
        e_ho = nxt[:, : base.lifting_.n] - psi @ fold.A_data_.T - u @ fold.B_data_.T
        Z = np.vstack([np.hstack([fold.psi_train_, fold.u_train_]), np.hstack([psi, u])])
        errs = np.vstack([fold.errors_train_, e_ho])
        best = max(best, float(lipschitz_lower_bound(Z, errs)))
    return best


def heldout_prediction_errors(dataset, lifting: "HankelLifting", ridge: float, horizon: int) -> dict:
    """Out-of-sample prediction errors by leave-one-trajectory-out refits.

    For every trajectory ``k``, the model is refitted on the others and
    predicts trajectory ``k``: the 1-step error is the RMS over its transitions
    of ``||x_{t+1} - C (A Psi_t + B u_t)||``; the T-step error is the largest
    ``||x_t - C Psi_t^pred||`` of the open-loop rollout from its first state
    over ``min(horizon, length)`` steps. Returns the means over folds
    (``heldout_1step``, ``heldout_Tstep``); NaN with fewer than two trajectories.
    """
    trajs = dataset.trajectories
    if len(trajs) < 2:
        return {"heldout_1step": float("nan"), "heldout_Tstep": float("nan")}
    one, multi = [], []
    for k in range(len(trajs)):
        rest = Dataset(tuple(t for i, t in enumerate(trajs) if i != k), dataset.task)
        fold = KoopmanModel(lifting=lifting, ridge=ridge).fit(rest)
        tr = trajs[k]
        psi, u, nxt = lifting.lift_trajectory(tr.states, tr.actions)
        pred = psi @ fold.A_data_.T + u @ fold.B_data_.T
        one.append(float(np.sqrt(np.mean(np.sum((nxt[:, : lifting.n] - pred) ** 2, axis=1)))))
        steps = min(horizon, tr.length)
        roll = fold.rollout(lifting.initial(tr.states[0]), tr.actions[:steps])
        multi.append(float(np.max(np.linalg.norm(roll[:, : lifting.n] - tr.states[: steps + 1], axis=1))))
    return {"heldout_1step": float(np.mean(one)), "heldout_Tstep": float(np.mean(multi))}
