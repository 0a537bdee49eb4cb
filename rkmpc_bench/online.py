"""What a Koopman model learns online: the pool of closed-loop transitions and the exact refit on it.

The online update of ``rkmpc`` (item 4 of :mod:`rkmpc_bench.controllers.rkmpc`)
is this one part, :class:`OnlineData`, with one contract:

* ``fit(model, ridge)`` takes the offline fit (its regressors
  ``z_i = [Psi_i; u_i]``, next states ``x_{i+1}``, errors (5) and ridge);
* ``reset()`` starts an episode from the offline data and model;
* ``error(psi, u, x)`` is the current model's one-step error (5) of the
  transition ``(Psi_t, u_t) -> x_{t+1}``;
* ``add(z, x, err)`` records that transition, and says whether the model changed.

``mode`` decides what ``add`` does:

``"none"``
    nothing: the model and the pool stay the offline ones.
``"errors"``
    the transition joins the pool (regressor, next state, error under the
    unchanged model).
``"refit"``
    it also joins the normal equations ``G = sum z z'``, ``b = sum z x'``
    (rank-one updates, no forgetting), ``(A_data, B_data)`` are refitted as
    the ridge solution ``(G + lambda I) W' = b`` -- exactly the batch fit on
    offline and online data together, not an approximate recursive filter --
    and every pool error is recomputed under the refitted model. With
    ``ridge_rule="adaptive"`` the ridge rule of the offline fit
    (:func:`rkmpc_bench.koopman.select_ridge`) is applied to every refit,
    the ridge never decreasing within an episode: closed-loop data near a
    steady state are nearly collinear, and a refit with the offline ridge was
    measured to inflate ``||A||_op`` from 1.4 to 30 within an episode.

The pool is kept in buffers that grow by doubling (appending a point is
amortised O(size of a point), not a copy of the pool), and the squared norms
of its regressors are kept with it for the nearest-point searches of the
Lipschitz tube (:attr:`OnlineData.Z_sqnorm_`).
"""
from __future__ import annotations

import numpy as np

from .koopman import RIDGE_GRID, amplifies

__all__ = ["OnlineData", "ONLINE_MODES", "RIDGE_RULES"]

#: What the online update records (module docstring).
ONLINE_MODES = ("none", "errors", "refit")

#: How the ridge of an online refit is chosen.
RIDGE_RULES = ("adaptive", "fixed")


class _Rows:
    """A stack of rows that grows by doubling its buffer; ``view()`` is the rows so far (C-contiguous)."""

    def __init__(self, rows: np.ndarray):
        rows = np.asarray(rows, dtype=float)
        self._buf = np.empty((max(2 * rows.shape[0], 16),) + rows.shape[1:])
        self._n = rows.shape[0]
        self._buf[: self._n] = rows

    def append(self, row) -> None:
        if self._n == self._buf.shape[0]:
            grown = np.empty((2 * self._buf.shape[0],) + self._buf.shape[1:])
            grown[: self._n] = self._buf[: self._n]
            self._buf = grown
        self._buf[self._n] = row
        self._n += 1

    def replace(self, rows: np.ndarray) -> None:
        """Overwrite every row so far (the same count)."""
        self._buf[: self._n] = rows

    def view(self) -> np.ndarray:
        return self._buf[: self._n]


class OnlineData:
    """The online transitions of one episode and the model refitted on them (see the module docstring).

    Parameters
    ----------
    mode : {"none", "errors", "refit"}
        What :meth:`add` records.
    ridge_rule : {"adaptive", "fixed"}
        With ``mode="refit"``: re-apply the ridge rule at every refit (the
        ridge only grows) or keep the offline ridge.

    Attributes
    ----------
    Z_, X_, E_ : ndarray, shape (n_pool, N + m), (n_pool, n), (n_pool, n)
        The pool's regressors ``[Psi; u]``, next states and errors (5) under
        the current model (offline points first).
    Z_sqnorm_ : ndarray, shape (n_pool,)
        ``||z_i||^2`` of every pool regressor.
    A_data_, B_data_ : ndarray
        The current learned rows of the model (the offline fit after ``reset``).
    ridge_ : float
        The ridge of the current model.
    points_ : int
        Transitions added in this episode.
    """

    def __init__(self, mode: str = "refit", ridge_rule: str = "adaptive"):
        if mode not in ONLINE_MODES:
            raise ValueError(f"online: expected one of {list(ONLINE_MODES)}, got {mode!r}")
        if ridge_rule not in RIDGE_RULES:
            raise ValueError(f"online_ridge: expected one of {list(RIDGE_RULES)}, got {ridge_rule!r}")
        self.mode, self.ridge_rule = mode, ridge_rule

    def fit(self, model, ridge: float) -> "OnlineData":
        """Keep the offline data of the fitted ``model`` (a :class:`~rkmpc_bench.koopman.KoopmanModel`) and its ridge."""
        Z = np.hstack([model.psi_train_, model.u_train_])
        X = model.x_next_train_.copy()
        self._offline = (Z, X, model.errors_train_.copy(), model.A_data_.copy(), model.B_data_.copy(), float(ridge))
        # normal equations of the fit (without the ridge), for the exact refit online
        self._G0 = Z.T @ Z
        self._b0 = Z.T @ X
        self._lifting = model.lifting_
        self._N = model.psi_train_.shape[1]
        self.reset()
        return self

    def reset(self) -> None:
        """Back to the offline data and model (the start of an episode)."""
        Z, X, E, A_data, B_data, ridge = self._offline
        self._Z, self._X, self._E = _Rows(Z), _Rows(X), _Rows(E)
        self._sq = _Rows(np.sum(Z ** 2, axis=1))
        self.A_data_, self.B_data_ = A_data.copy(), B_data.copy()
        self._G, self._b = self._G0.copy(), self._b0.copy()
        self.ridge_ = ridge
        self.points_ = 0

    @property
    def Z_(self) -> np.ndarray:
        return self._Z.view()

    @property
    def X_(self) -> np.ndarray:
        return self._X.view()

    @property
    def E_(self) -> np.ndarray:
        return self._E.view()

    @property
    def Z_sqnorm_(self) -> np.ndarray:
        return self._sq.view()

    def error(self, psi, u, x) -> np.ndarray:
        """The current model's one-step error (5): ``x - A_data psi - B_data u``."""
        return x - self.A_data_ @ psi - self.B_data_ @ u

    def add(self, z, x, err) -> bool:
        """Record the transition ``z = [Psi_t; u_t] -> x`` with its error ``err`` (:meth:`error`).

        Returns whether the model changed (``mode="refit"``: always).
        """
        if self.mode == "none":
            return False
        self._Z.append(z)
        self._X.append(x)
        self._sq.append(float(np.sum(z ** 2)))
        self.points_ += 1
        if self.mode == "errors":
            self._E.append(err)
            return False
        self._G += np.outer(z, z)
        self._b += np.outer(z, x)
        self._refit()
        Zp, N = self.Z_, self._N
        self._E.append(err)   # a placeholder row, overwritten with every pool error under the refitted model
        self._E.replace(self.X_ - Zp[:, :N] @ self.A_data_.T - Zp[:, N:] @ self.B_data_.T)
        return True

    def _refit(self) -> None:
        """Ridge solution on the normal equations; the ridge grows along the grid while the model amplifies."""
        N, p = self._N, self._G.shape[0]
        grid = [lam for lam in RIDGE_GRID if lam > self.ridge_] if self.ridge_rule == "adaptive" else []
        lam = self.ridge_
        while True:
            G = self._G + lam * np.eye(p)
            Wt = np.linalg.solve(G, self._b) if lam > 0 else np.linalg.lstsq(G, self._b, rcond=None)[0]
            A_data, B_data = Wt[:N].T.copy(), Wt[N:].T.copy()
            A = self._lifting.assemble(A_data, B_data)[0]
            if not grid or not amplifies(A):
                break
            lam = grid.pop(0)
        self.ridge_ = lam
        self.A_data_, self.B_data_ = A_data, B_data
