r"""The error tube of the sound RK-MPC: back-offs through the model's own response.

This module holds the mathematics shared by the robust controllers: the tube
bound (the analogue of the paper's Prop. 4, without its products of operator
norms), its constant coefficient matrices, and the one-step coverage check.

Setting
-------
True lifted dynamics (2a) and surrogate trajectory (10)::

    Psi_{t+1} = A Psi_t + B u_t + E eps_x(Psi_t, u_t),     E = [I_n; 0]   (N x n)
    S_{t+1}   = A S_t   + B u_t + E eps_t^sur,             S_0 = Psi_0

with ``eps_t^sur = eps_x(z_t^tr)`` the (measured) model error at a data point
``z_t^tr = [Psi_t^tr; u_t^tr]`` (eq. (5); training or online data), and
``eps_x`` ``L``-Lipschitz in ``z = [Psi; u]`` (Assumption 1).

Proposition (tube bound)
------------------------
Let ``s_j >= ||[S_j; u_j] - z_j^tr||`` for ``j = 0..T-1``. Define the
strictly lower-triangular ``D[j, k] = ||A^(j-1-k) E||_op`` (``k < j``), the
lower-triangular nonnegative ``M = L (I - L D)^(-1)``, and for every state
constraint row ``p_i`` the gains ``G[i, k] = ||p_i' C A^k E||`` (a row-vector
2-norm). Then, for every ``t = 1..T`` and every constraint ``i``,

    |p_i' C (Psi_t - S_t)| <= Gamma_{i,t} := sum_{j<t} G[i, t-1-j] beta_j,     beta = M s,

and ``||Psi_t - S_t|| <= delta_t := sum_{j<t} ||A^(t-1-j) E||_op beta_j``.
So ``p_i' C S_t + Gamma_{i,t} <= q_i`` for all ``i, t`` implies
``C Psi_t in SafeSet`` (eq. (12)). ``Gamma = W s`` with the constant,
elementwise nonnegative ``W[i, t, :] = G[i, t-1-.] M``: the tightened
constraints are second-order-cone constraints in ``(S, u, s)`` and the problem
stays one DPP SOCP.

Proof. Let ``e_t = Psi_t - S_t`` (so ``e_0 = 0``) and
``w_t = eps_x(Psi_t, u_t) - eps_t^sur``. Subtracting the two recursions,
``e_{t+1} = A e_t + E w_t``, hence ``e_t = sum_{j<t} A^(t-1-j) E w_j``
(*the error enters only the state rows*, and is propagated by the model's
own response ``A^k E``, not by ``||A||_op^k``). By the triangle inequality and
Assumption 1 (the inputs of both trajectories are the same ``u_j``)::

    ||w_j|| <= ||eps_x(Psi_j,u_j) - eps_x(S_j,u_j)|| + ||eps_x(S_j,u_j) - eps_x(z_j^tr)||
            <= L ||e_j|| + L s_j.

Induction on ``j``: if ``||e_k|| <= delta_k`` and ``||w_k|| <= beta_k`` for
``k < j`` then ``||e_j|| <= sum_{k<j} D[j,k] beta_k = delta_j`` and
``||w_j|| <= L delta_j + L s_j = beta_j``, where ``beta = L s + L D beta``, i.e.
``(I - L D) beta = L s``. ``D`` is strictly lower triangular, so
``(I - L D)^(-1) = sum_{k<T} (L D)^k`` exists and is elementwise nonnegative.
Finally ``|p_i' C e_t| <= sum_{j<t} |p_i' C A^(t-1-j) E w_j|
<= sum_{j<t} G[i, t-1-j] ||w_j||``.  QED.

Compared with (15): the paper bounds ``||e_t||`` by ``(||A||_op + L)^t``-type
products (ERRATA 12), and ``||A||_op >= 1`` for every Hankel model, so its
back-offs explode; here the coefficients are the model's actual gains from an
error at step ``j`` to constraint ``i`` at step ``t``, which decay when the model
is stable along those directions. The soundness rests entirely on ``L`` being
a valid Lipschitz constant where the system goes (see ``coverage``).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from rkmpc_bench.koopman import LipschitzPool, validated_lipschitz

__all__ = ["TubeMatrices", "tube_matrices", "tube_backoffs", "one_step_covered", "opposite_row_pairs",
           "LipschitzTube", "LIPSCHITZ"]

#: How ``L_eps`` of the Lipschitz tube is obtained (:class:`LipschitzTube`).
LIPSCHITZ = ("lower", "scaled", "validated")

#: Coefficients are capped here (finite data for the solver). A back-off of this size makes every
#: tightened constraint with offsets below it infeasible, exactly as the uncapped value would.
_HUGE = 1e12


@dataclass(frozen=True)
class TubeMatrices:
    """Constant coefficients of the tube for one ``(A, L, rows, T)``.

    Attributes
    ----------
    W : ndarray (n_rows, T, T)
        ``Gamma[i, t-1] = W[i, t-1, :] @ s`` (back-off of row ``i`` at step ``t``).
    M : ndarray (T, T)
        ``beta = M s`` (bounds of the error mismatches ``||w_j||``).
    D : ndarray (T + 1, T)
        ``delta_t = D[t] @ beta`` bounds ``||Psi_t - S_t||``; row ``t`` has
        ``||A^(t-1-j) E||_op`` for ``j < t``.
    """

    W: np.ndarray
    M: np.ndarray
    D: np.ndarray

    def W_stacked(self) -> np.ndarray:
        """``W`` as a ``(T * n_rows, T)`` matrix, row ``t * n_rows + i`` (column-major reshape order)."""
        n_rows, T, _ = self.W.shape
        return self.W.transpose(1, 0, 2).reshape(T * n_rows, T)

    def delta(self, s) -> np.ndarray:
        """``delta_t`` for ``t = 0..T`` given the distances ``s``."""
        return self.D @ (self.M @ np.asarray(s, dtype=float))


def _finite(X: np.ndarray) -> np.ndarray:
    """``X`` with NaN and +inf replaced by the cap (an overflowed coefficient is a huge one)."""
    return X if np.isfinite(X).all() else np.nan_to_num(X, nan=_HUGE, posinf=_HUGE)


@functools.lru_cache(maxsize=16)
def _lags(T: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of the tube for horizon ``T`` (read-only): ``max(t - 1 - j, 0)`` and ``j < t``, ``t = 0..T``."""
    lag = np.arange(T + 1)[:, None] - 1 - np.arange(T)[None, :]
    past = lag >= 0
    idx = np.where(past, lag, 0)
    idx.flags.writeable = False
    past.flags.writeable = False
    return idx, past


def tube_matrices(A: np.ndarray, E: np.ndarray, rows: np.ndarray, L: float, T: int) -> TubeMatrices:
    """Coefficient matrices of the tube bound (module docstring) for horizon ``T``.

    Parameters
    ----------
    A : ndarray (N, N)
        Lifted state matrix of the model.
    E : ndarray (N, n)
        Where the model error enters (``[I_n; 0]``).
    rows : ndarray (n_rows, N)
        The constraint rows in lifted coordinates (``P C``).
    L : float
        Lipschitz constant of ``eps_x`` (must be a valid upper bound for a guarantee).
    T : int
        Horizon.
    """
    if not (np.isfinite(L) and L >= 0):
        raise ValueError(f"L: expected a nonnegative finite Lipschitz constant, got {L!r}")
    N = A.shape[0]
    rows = np.asarray(rows, dtype=float).reshape(-1, N)
    # powers A^k E for k = 0..T-1
    AkE = np.empty((T, N, E.shape[1]))
    AkE[0] = E
    for k in range(1, T):
        AkE[k] = A @ AkE[k - 1]
    # ||A^k E||_op = sqrt(largest eigenvalue of the small Gram (A^k E)'(A^k E)), one batched call
    gram = np.einsum("kni,knj->kij", AkE, AkE)
    op = np.sqrt(np.clip(np.linalg.eigvalsh(gram)[:, -1], 0.0, None))
    G = np.linalg.norm(np.einsum("in,knm->ikm", rows, AkE), axis=2)         # G[i, k] = ||p_i' C A^k E||
    lag_idx, past = _lags(T)                # lag[t, j] = t - 1 - j (clipped at 0), past = j < t
    D = np.where(past, op[lag_idx], 0.0)                                     # D[t, j] = ||A^(t-1-j) E||_op
    # M = L (I - L D)^(-1) with D = D[:T] strictly lower triangular *Toeplitz* (D[t, j] = op[t-1-j]).
    # Lower-triangular Toeplitz matrices are closed under products and inverses, so
    # (I - L D)^(-1)[t, j] = c[t - j] with c_0 = 1, c_t = L sum_{j<t} op[t-1-j] c_j (forward
    # substitution on the first column): T^2/2 products, never a division, so no singular matrix
    # can occur even when L D is astronomically large (a model that amplifies); the result may
    # then overflow, see below. Exact arithmetic gives c >= 0.
    c = np.zeros(T)
    c[0] = 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(1, T):
            c[t] = L * float(op[t - 1::-1] @ c[:t])
        M = np.where(past[1:], L * c[lag_idx[1:]], 0.0)   # M[t, j] = L c[t - j] (lag[t+1, j] = t - j)
    M = np.clip(_finite(M), 0.0, _HUGE)
    # W[i, t-1, :] = sum_{j<t} G[i, t-1-j] M[j, :]
    Gt = np.where(past[1:], G[:, lag_idx[1:]], 0.0)                          # Gt[i, t-1, j] = G[i, t-1-j], j < t
    with np.errstate(over="ignore", invalid="ignore"):
        W = np.clip(_finite(Gt @ M), 0.0, _HUGE)
    return TubeMatrices(W=W, M=M, D=D)


def tube_backoffs(tm: TubeMatrices, s) -> np.ndarray:
    """Back-offs ``Gamma`` (n_rows, T) for the distances ``s`` (T,)."""
    return np.einsum("itj,j->it", tm.W, np.asarray(s, dtype=float))


def one_step_covered(realised_error, surrogate_error, z, z_tr, L, rtol: float = 1e-9) -> tuple[bool, float, float]:
    """Whether a realised one-step model error lies within the bound the controller used.

    The bound at the first step is ``||eps_x(z) - eps^sur|| <= L ||z - z^tr||``
    (the ``j = 0`` term of the tube, where ``e_0 = 0``).

    Returns
    -------
    covered : bool
    mismatch : float
        ``||eps_x(z) - eps^sur||``.
    bound : float
        ``L ||z - z^tr||``.
    """
    mismatch = float(np.linalg.norm(np.asarray(realised_error) - np.asarray(surrogate_error)))
    bound = float(L * np.linalg.norm(np.asarray(z) - np.asarray(z_tr)))
    return mismatch <= bound * (1 + rtol) + 1e-12, mismatch, bound


def opposite_row_pairs(P, q, rtol: float = 1e-12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of opposite rows ``P[i] = -P[k]`` (``i < k``) of ``P x <= q``, with their widths ``q_i + q_k``.

    For a box these are the lower and upper bound of each state. Returns
    ``(i, k, width)`` as arrays (empty when there is no pair).
    """
    P = np.asarray(P, dtype=float)
    q = np.asarray(q, dtype=float)
    ii, kk = [], []
    for i in range(P.shape[0]):
        scale = max(np.max(np.abs(P[i])), 1.0) if P.shape[1] else 1.0
        for k in range(i + 1, P.shape[0]):
            if np.all(np.abs(P[i] + P[k]) <= rtol * scale):
                ii.append(i)
                kk.append(k)
                break
    i, k = np.array(ii, dtype=int), np.array(kk, dtype=int)
    return i, k, q[i] + q[k]


class LipschitzTube:
    """The Lipschitz response tube of ``rkmpc`` (``tube="lipschitz"``) as one part: ``L``, its growth online, ``W``, coverage.

    The controller's formulation holds the distances ``s`` and the
    constraints ``X + W s <= q`` (the proposition above); this part decides
    the numbers, with one contract:

    * :meth:`fit` -- offline: the estimate ``L_offline_`` of ``L_eps``
      (``estimate``: ``"lower"``, the sample constant (9), a *lower* bound,
      ERRATA 8; ``"scaled"``, ``factor`` times it; ``"validated"``,
      leave-one-trajectory-out refits, :func:`~rkmpc_bench.koopman.validated_lipschitz`);
    * :meth:`reset` -- an episode starts: ``L_ = L_offline_``, no plan recorded;
    * :meth:`refresh` -- the model or ``L`` changed: the tube coefficients
      :class:`TubeMatrices` for the current ``(A, E)`` and ``L_``;
    * :meth:`record_plan` / :meth:`forget_plan` -- the first step of the plan
      that acted (its point, data point and surrogate error), or none;
    * :meth:`observe` -- after a transition: the one-step coverage of the
      recorded plan (:func:`one_step_covered`, the ``j = 0`` term of the
      tube) and, with online data, ``L_`` raised to ``factor`` times (9) over
      the enlarged pool (never lowered; ``online=False`` keeps the offline
      value). Returns whether ``L_`` changed.

    Parameters
    ----------
    estimate : {"lower", "scaled", "validated"}
    factor : float
        Multiplies the estimate.
    online : bool
        Whether online data may raise ``L``.

    Attributes
    ----------
    L_lower_, L_offline_, L_ : float
        (9) on the training data, the offline estimate, the current value.
    matrices_ : TubeMatrices
        The coefficients of the last :meth:`refresh`.
    last_plan_ : tuple or None
        ``(z_0, eps_sur_0, z_0^tr, L)`` of the plan that acted last.
    coverage_hits, coverage_steps : int
        Steps whose realised one-step error lay within the recorded plan's bound.
    """

    def __init__(self, estimate: str = "lower", factor: float = 1.0, online: bool = True):
        if estimate not in LIPSCHITZ:
            raise ValueError(f"lipschitz: expected one of {list(LIPSCHITZ)}, got {estimate!r}")
        self.estimate, self.factor, self.online = estimate, float(factor), bool(online)

    def fit(self, model, dataset, ridge: float, d_x: int, d_u: int, history: str, relative=()) -> "LipschitzTube":
        """Estimate ``L_eps`` from ``model``'s training data (the validated estimate refits on ``dataset``'s folds
        with the model's lifting ``d_x, d_u, history, relative`` and ``ridge``)."""
        self.L_lower_ = float(model.lipschitz_lower_bound())
        if self.estimate == "validated":
            base = validated_lipschitz(dataset, d_x, d_u, ridge, history, relative)
        else:
            base = self.L_lower_
        self.L_offline_ = self.factor * base
        if not np.isfinite(self.L_offline_):
            raise ValueError("L_eps: the Lipschitz estimate is infinite (duplicate data points with different errors)")
        return self

    def reset(self, online_data) -> None:
        """Start an episode over the pool of ``online_data`` (:class:`rkmpc_bench.online.OnlineData`, reset)."""
        self.L_ = self.L_offline_
        self._pool = LipschitzPool(online_data.Z_) if online_data.mode == "refit" else None
        self.last_plan_ = None
        self.coverage_hits = self.coverage_steps = 0

    def refresh(self, A, E, rows, horizon: int) -> TubeMatrices:
        """The coefficients of the tube for the model ``(A, E)``, the constraint rows ``rows = P C`` and ``L_``."""
        self.matrices_ = tube_matrices(A, E, rows, self.L_, horizon)
        return self.matrices_

    def record_plan(self, z0, eps0, z0_tr) -> None:
        """The first step of the plan that acts: its point ``[Psi_0; u_0]``, surrogate error and data point."""
        self.last_plan_ = (z0, eps0, z0_tr, self.L_)

    def forget_plan(self) -> None:
        """No plan of this tube acts (no coverage sample at the next transition)."""
        self.last_plan_ = None

    def observe(self, z, err, online_data, refitted: bool) -> bool:
        """Coverage of the recorded plan at the realised error ``err`` of ``z``; ``L_`` grown by the pool. Changed?"""
        if self.last_plan_ is not None:
            z_prev, eps0, ztr0, L = self.last_plan_
            ok, _, _ = one_step_covered(err, eps0, z_prev, ztr0, L)
            self.coverage_hits += int(ok)
            self.coverage_steps += 1
        if online_data.mode == "none":
            return False
        if refitted:                       # every pool error changed: (9) over the pool, z-distances kept
            self._pool.add(z)
            L_pool = self._pool.bound(online_data.E_)
        else:                              # only the new point's pairs are new
            new = online_data.Z_[:-1]
            dz = np.linalg.norm(new - z, axis=1)
            de = np.linalg.norm(online_data.E_[:-1] - err, axis=1)
            ok = dz > 0
            L_pool = float(np.max(de[ok] / dz[ok])) if np.any(ok) else 0.0
        L_new = max(self.L_, self.factor * L_pool) if self.online else self.L_
        if np.isfinite(L_new) and L_new != self.L_:
            self.L_ = L_new
            return True
        return False
