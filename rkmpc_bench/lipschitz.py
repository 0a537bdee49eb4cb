"""The sample Lipschitz constant (9) of the model error, in one batch or over a growing pool.

:func:`lipschitz_lower_bound` computes (9) for any error data, chunked and
vectorised; :class:`LipschitzPool` keeps the pairwise distances of a pool
that grows by one point per step while all its errors change (online refit).

ERRATA 8 -- (9) is a *lower* bound of the true Lipschitz constant of the
error, not an upper bound; the functions here return exactly (9) and say so.
"""
from __future__ import annotations

import numpy as np

from .validation import as_rows, as_vector, check_count

__all__ = ["lipschitz_lower_bound", "LipschitzPool"]

# Relative threshold below which a squared distance obtained with the Gram
# trick is recomputed from explicit differences (see lipschitz_lower_bound).
_GRAM_REL_TOL = 1e-6


def lipschitz_lower_bound(Z, errors, chunk: int = 2048, return_pair: bool = False):
    """Sample Lipschitz constant ``L_eps^-`` of eq. (9).

    .. math::

        L_\\epsilon^-(\\mathcal{Z}) = \\max_{i \\neq j}
        \\frac{\\|e_i - e_j\\|}{\\|z_i - z_j\\|}, \\qquad z_i = [\\Psi_i; u_i],
        \\ e_i = \\epsilon_x(\\Psi_i, u_i).

    This is a **lower** bound of the true Lipschitz constant of the error
    (ERRATA 8): a maximum over samples cannot exceed the supremum over the
    domain. It is *not* the upper bound the guarantees of Prop. 4/5 need.

    Parameters
    ----------
    Z : array_like, shape (N_D, p)
        Regressor points ``z_i = [Psi_i; u_i]`` as rows.
    errors : array_like, shape (N_D, q)
        Errors ``e_i`` at those points (e.g. eq. (5)).
    chunk : int, default 2048
        Pairs are processed in blocks of ``chunk x chunk``; memory is
        ``O(chunk^2)`` whatever ``N_D``.
    return_pair : bool, default False
        Also return the maximising pair ``(i, j)`` (``None`` if no pair counts).

    Returns
    -------
    L : float
        The maximum ratio. ``0.0`` when there is no pair of distinct points
        (``N_D < 2``, or all points coincide with equal errors). ``inf`` when
        two points have the same ``z`` but different errors: no finite
        Lipschitz constant explains them (with exact comparisons -- in data
        such duplicates arise from identical lifted states and inputs whose
        next states differ, i.e. noise or a non-deterministic system).
    pair : tuple of int or None
        Only with ``return_pair``.

    Notes
    -----
    Squared distances are computed blockwise with the Gram trick
    ``||a - b||^2 = ||a||^2 + ||b||^2 - 2 a.b`` on mean-centred data and
    clamped at 0. That formula loses relative accuracy when the distance is
    small compared with the norms, so every pair whose squared ``z``-distance
    is below ``1e-6 (||z_i||^2 + ||z_j||^2)`` (centred), as well as each
    block's maximising pair, is recomputed from explicit differences. Pairs
    with an exactly zero ``z``-distance are skipped if their errors are equal
    and yield ``inf`` otherwise.
    """
    Z = as_rows(Z, None, "Z")
    Err = as_rows(errors, None, "errors")
    if Err.shape[0] != Z.shape[0]:
        raise ValueError(
            f"errors: expected {Z.shape[0]} rows (one per row of Z), got {Err.shape[0]}"
        )
    chunk = check_count(chunk, "chunk", 1)
    nd = Z.shape[0]
    best, best_pair = 0.0, None
    if nd < 2:
        return (best, best_pair) if return_pair else best

    Zc = Z - Z.mean(axis=0)
    Ec = Err - Err.mean(axis=0)
    zsq = np.einsum("ij,ij->i", Zc, Zc)
    esq = np.einsum("ij,ij->i", Ec, Ec)
    width = Z.shape[1] + Err.shape[1]
    batch = max(1, (chunk * chunk) // max(1, width))  # explicit-difference batch size

    def direct(ii, jj):
        """Exact squared distances of the pairs (ii[k], jj[k])."""
        dz = np.empty(ii.shape[0])
        de = np.empty(ii.shape[0])
        for s in range(0, ii.shape[0], batch):
            a, b = ii[s : s + batch], jj[s : s + batch]
            dZ = Z[a] - Z[b]
            dE = Err[a] - Err[b]
            dz[s : s + batch] = np.einsum("ij,ij->i", dZ, dZ)
            de[s : s + batch] = np.einsum("ij,ij->i", dE, dE)
        return dz, de

    tri_cache: dict[int, np.ndarray] = {}
    for a0 in range(0, nd, chunk):
        a1 = min(a0 + chunk, nd)
        Za, Ea = Zc[a0:a1], Ec[a0:a1]
        for b0 in range(a0, nd, chunk):
            b1 = min(b0 + chunk, nd)
            Zb, Eb = Zc[b0:b1], Ec[b0:b1]
            # in-place arithmetic keeps a handful of (chunk, chunk) arrays alive
            dz = Za @ Zb.T
            dz *= -2.0
            dz += zsq[a0:a1, None]
            dz += zsq[None, b0:b1]
            np.maximum(dz, 0.0, out=dz)
            tol = zsq[a0:a1, None] + zsq[None, b0:b1]
            tol *= _GRAM_REL_TOL
            near = dz <= tol
            del tol
            if a0 == b0:  # diagonal block: pairs i < j only
                k = a1 - a0
                if k not in tri_cache:
                    tri_cache[k] = np.tril(np.ones((k, k), dtype=bool))
                invalid = tri_cache[k]
                near &= ~invalid
                far = ~near
                far &= ~invalid
            else:
                far = ~near
            # far pairs: Gram-trick ratio of squared distances (dz > 0 there)
            if np.any(far):
                ratio = Ea @ Eb.T
                ratio *= -2.0
                ratio += esq[a0:a1, None]
                ratio += esq[None, b0:b1]
                np.maximum(ratio, 0.0, out=ratio)
                np.divide(ratio, dz, out=ratio, where=far)
                ratio[~far] = -1.0
                flat = int(np.argmax(ratio))
                if ratio.flat[flat] > 0.0:
                    i, j = np.unravel_index(flat, ratio.shape)
                    dz1, de1 = direct(np.array([a0 + i]), np.array([b0 + j]))
                    r = float(np.sqrt(de1[0] / dz1[0]))
                    if r > best:
                        best, best_pair = r, (int(a0 + i), int(b0 + j))
                del ratio
            del dz, far
            # near pairs: recompute exactly
            ii, jj = np.nonzero(near)
            if ii.size:
                dz1, de1 = direct(ii + a0, jj + b0)
                dup = dz1 == 0.0
                bad = dup & (de1 > 0.0)
                if np.any(bad):
                    k = int(np.argmax(bad))
                    pair = (int(ii[k] + a0), int(jj[k] + b0))
                    return (np.inf, pair) if return_pair else np.inf
                ok = ~dup
                if np.any(ok):
                    r2 = np.zeros_like(dz1)
                    r2[ok] = de1[ok] / dz1[ok]
                    k = int(np.argmax(r2))
                    r = float(np.sqrt(r2[k]))
                    if r > best:
                        best, best_pair = r, (int(ii[k] + a0), int(jj[k] + b0))
    return (best, best_pair) if return_pair else best


class LipschitzPool:
    """The sample Lipschitz constant (9) over a growing pool whose errors change (online refit).

    ``lipschitz_lower_bound(Z, E)`` recomputes every pairwise ``z``-distance at
    each call, though online only one point joins the pool per step while
    *all* errors change (a refit changes every residual). This keeps, for all
    pairs ``i < j``, the reciprocal squared ``z``-distance (``n x n``, zero on
    and below the diagonal), extends it by one exact row per :meth:`add`
    (explicit differences, ``O(n p)``), and per :meth:`bound` forms only the
    squared error distances (a Gram product of the ``n x q`` errors) and one
    elementwise product: the same maximum as :func:`lipschitz_lower_bound` on
    the same data (tested), with a few ``n x n`` passes instead of a dozen.

    Accuracy: the ``z``-distances are exact (the initial ones by the Gram
    trick, with every pair whose squared distance is below ``1e-6
    (||z_i||^2 + ||z_j||^2)`` recomputed from explicit differences, as in
    :func:`lipschitz_lower_bound`); such near pairs are kept apart and get
    exact error distances at every :meth:`bound`, and the maximising pair is
    recomputed exactly. Zero ``z``-distance with different errors gives ``inf``.
    """

    def __init__(self, Z):
        Z = as_rows(Z, None, "Z")
        n = Z.shape[0]
        self._cap = max(16, 2 * n)
        self._inv = np.zeros((self._cap, self._cap))
        self._near_i: list[int] = []
        self._near_j: list[int] = []
        self._near_dz: list[float] = []
        self._Z = np.empty((self._cap, Z.shape[1]))
        self._Z[:n] = Z
        self._n = n
        if n > 1:
            Zc = Z - Z.mean(axis=0)
            zsq = np.einsum("ij,ij->i", Zc, Zc)
            dz = zsq[:, None] + zsq[None, :] - 2.0 * (Zc @ Zc.T)
            near = np.triu(dz <= _GRAM_REL_TOL * (zsq[:, None] + zsq[None, :]), 1)
            ii, jj = np.nonzero(near)
            d = Z[ii] - Z[jj]
            self._add_near(ii, jj, np.einsum("ij,ij->i", d, d))
            far = np.triu(~near, 1)
            self._inv[:n, :n] = np.where(far, 1.0 / np.where(far, dz, 1.0), 0.0)

    def _add_near(self, ii, jj, dz) -> None:
        self._near_i += [int(v) for v in ii]
        self._near_j += [int(v) for v in jj]
        self._near_dz += [float(v) for v in dz]

    @property
    def n(self) -> int:
        return self._n

    def add(self, z) -> None:
        """Append one point ``z`` (its exact squared distances to every point)."""
        z = as_vector(z, self._Z.shape[1], "z")
        n = self._n
        if n + 1 > self._cap:
            cap = 2 * self._cap
            inv = np.zeros((cap, cap))
            inv[:n, :n] = self._inv[:n, :n]
            Zg = np.empty((cap, self._Z.shape[1]))
            Zg[:n] = self._Z[:n]
            self._inv, self._Z, self._cap = inv, Zg, cap
        if n:
            d = self._Z[:n] - z
            row = np.einsum("ij,ij->i", d, d)
            mean = (self._Z[:n].sum(axis=0) + z) / (n + 1)
            zc = np.einsum("ij,ij->i", self._Z[:n] - mean, self._Z[:n] - mean)
            znew = float((z - mean) @ (z - mean))
            near = row <= _GRAM_REL_TOL * (zc + znew)
            self._inv[:n, n] = np.where(near, 0.0, 1.0 / np.where(near, 1.0, row))
            idx = np.flatnonzero(near)
            self._add_near(idx, np.full(idx.size, n), row[idx])
        self._Z[n] = z
        self._n = n + 1

    def bound(self, errors) -> float:
        """``max_{i != j} ||e_i - e_j|| / ||z_i - z_j||`` over the pool, as :func:`lipschitz_lower_bound`."""
        n = self._n
        E = as_rows(errors, None, "errors")
        if E.shape[0] != n:
            raise ValueError(f"errors: expected {n} rows (one per pool point), got {E.shape[0]}")
        if n < 2:
            return 0.0
        best = 0.0
        if self._near_i:                                    # near pairs: exact error distances
            ii, jj = np.array(self._near_i), np.array(self._near_j)
            dz = np.array(self._near_dz)
            d = E[ii] - E[jj]
            de = np.einsum("ij,ij->i", d, d)
            if np.any((dz == 0.0) & (de > 0.0)):
                return float("inf")
            ok = dz > 0.0
            if np.any(ok):
                best = float(np.sqrt(np.max(de[ok] / dz[ok])))
        Ec = E - E.mean(axis=0)
        esq = np.einsum("ij,ij->i", Ec, Ec)
        ratio = Ec @ Ec.T                                    # -> squared error distance / squared z-distance
        ratio *= -2.0
        ratio += esq[:, None]
        ratio += esq[None, :]
        ratio *= self._inv[:n, :n]                           # 0 for near pairs and i >= j
        k = int(np.argmax(ratio))
        if ratio.flat[k] > 0.0:
            i, j = divmod(k, n)
            d = E[i] - E[j]                                  # the maximising pair, exactly
            dzij = self._Z[i] - self._Z[j]
            best = max(best, float(np.sqrt((d @ d) / (dzij @ dzij))))
        return best
