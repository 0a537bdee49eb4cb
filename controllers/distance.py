r"""The distance bounds of the Lipschitz tube, one part per norm: the 2-norm (SOCP) and its polyhedral upper bounds (QP).

The Lipschitz tube of :mod:`controllers.tube` needs, for ``j = 0..T-1``, a
variable ``s_j`` with

    s_j >= ||d_j||_2,      d_j = [S_j; u_j] - z_j^tr in R^k,  k = N + m,

and, with the terminal ellipsoid, an upper bound of ``||v||_2`` for
``v = P^(1/2)(S_T - psi_st)``. Its back-offs ``Gamma = W s`` have ``W >= 0``,
so any larger ``s`` is sound too (a wider tube, never a less safe one). A
distance part gives those bounds in every form the controller needs, with
one contract:

==========================  ==================================================
``constraints(D, s)``       CVXPY constraints ``s_j >= bound(d_j)`` for the
                            columns of ``D``, and their auxiliary variables
``least(D)``                the least admissible ``s`` for a plan (numpy)
``terminal(v)``             a CVXPY expression ``>= ||v||_2``, its constraints
                            and auxiliary variables
``numeric_vars(k, T)``      the auxiliary variables ``(name, size, nonneg)``
                            of the numeric problem data
``numeric_rows(...)``       the bounds as linear rows ``G x <= h`` and cones
``numeric_terminal_vars``,  the same for the terminal bound
``numeric_terminal(...)``
==========================  ==================================================

:class:`L2Distance` is exact (one second-order cone per step: ``rkmpc``
with ``tube: lipschitz``); :class:`L1Distance` and :class:`LinfDistance`
replace each cone by linear rows (``rkmpc-qp``, whose module docstring proves
``||d||_2 <= ||d||_1`` and ``||d||_2 <= sqrt(k) ||d||_inf``, both tight, and
why they keep the tube sound: the QP's feasible set is a subset of the SOCP's).
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np

__all__ = ["L2Distance", "L1Distance", "LinfDistance", "DISTANCES", "norm_factor"]


def norm_factor(norm: str, k: int) -> float:
    """The ``c`` with ``||d||_2 <= c ||d||_norm`` for all ``d in R^k``: 1 for l1, ``sqrt(k)`` for linf."""
    if norm == "l1":
        return 1.0
    if norm == "linf":
        return float(np.sqrt(k))
    raise ValueError(f"norm: expected one of ['l1', 'linf'], got {norm!r}")


class L2Distance:
    """``s_j >= ||d_j||_2``: one second-order cone per step (exact)."""

    name = "l2"

    def constraints(self, D, s) -> tuple[list, list]:
        """``s_j >= ||d_j||_2`` for the columns ``d_j`` of ``D`` (one SOC each); ``(constraints, aux variables)``."""
        return [s >= cp.norm(D, 2, axis=0)], []

    def least(self, D) -> np.ndarray:
        """The least ``s`` the constraints admit for the columns of ``D``: ``||d_j||_2``."""
        return np.linalg.norm(D, axis=0)

    def terminal(self, v) -> tuple:
        """An expression ``>= ||v||_2`` (here the norm itself), its constraints and aux variables."""
        return cp.norm(v, 2), [], []

    def numeric_vars(self, k: int, T: int) -> list:
        """Auxiliary variables ``(name, size, nonneg)`` of the distance bounds (none: one cone each)."""
        return []

    def numeric_rows(self, Mz, c, layout, n, const=None) -> tuple[list, list]:
        """``s_j >= ||Mz_j u + c_j||_2`` as cones ``(G, h)`` with ``h - G x in SOC``; ``(linear rows, cones)``."""
        T, k, nu_ = Mz.shape
        i = layout["s"][0]
        cones = []
        for j in range(T):
            G = np.zeros((k + 1, n))
            G[0, i + j] = -1.0
            G[1:, :nu_] = -Mz[j]
            cones.append((G, np.concatenate([[0.0], c[j]])))
        return [], cones

    def numeric_terminal_vars(self, N: int) -> list:
        """Auxiliary variables of the terminal bound (none: a cone)."""
        return []

    def numeric_terminal(self, vu, vc, layout, n, Wterm) -> tuple:
        """``||vu u + vc||_2 + Wterm' s <= 1 (+ sig_T)`` as one cone; ``(linear rows, cones, None)``."""
        nu_ = layout["u"][1]
        G = np.zeros((vu.shape[0] + 1, n))
        i, j = layout["s"]
        G[0, i:j] = Wterm
        if "sig_T" in layout:
            G[0, layout["sig_T"][0]] = -1.0
        G[1:, :nu_] = -vu
        return [], [(G, np.concatenate([[1.0], vc]))], None


class L1Distance:
    """``s_j >= ||d_j||_1 >= ||d_j||_2`` with ``-a_j <= d_j <= a_j``, ``s_j >= 1' a_j``: linear rows."""

    name = "l1"

    def constraints(self, D, s) -> tuple[list, list]:
        k, T = D.shape
        a = cp.Variable((k, T), name="abs_dist")          # a_ij >= |d_ij|
        return [D <= a, -a <= D, s >= cp.sum(a, axis=0)], [a]

    def least(self, D) -> np.ndarray:
        return np.abs(D).sum(axis=0)

    def terminal(self, v) -> tuple:
        b = cp.Variable(v.shape[0], name="abs_terminal")
        return cp.sum(b), [v <= b, -b <= v], [b]

    def numeric_vars(self, k: int, T: int) -> list:
        return [("a", k * T, False)]

    def numeric_rows(self, Mz, c, layout, n, const=None) -> tuple[list, list]:
        """The bounds of :meth:`constraints` as rows ``G x <= h`` (``d_j = Mz_j u + c_j``)."""
        T, k, nu_ = Mz.shape
        D, d = Mz.reshape(k * T, nu_), c.ravel()                    # row j k + i: entry i of d_j
        i_s, ia = layout["s"][0], layout["a"][0]
        out = []
        for sgn in (1.0, -1.0):                                    # +-d_ij <= a_ij
            G = np.zeros((k * T, n))
            G[:, :nu_] = sgn * D
            G[:, ia:ia + k * T] = -np.eye(k * T)
            out.append((G, -sgn * d))
        G = np.zeros((T, n))                                       # sum_i a_ij <= s_j
        G[:, ia:ia + k * T] = np.kron(np.eye(T), np.ones((1, k)))
        G[:, i_s:i_s + T] = -np.eye(T)
        out.append((G, np.zeros(T)))
        return out, []

    def numeric_terminal_vars(self, N: int) -> list:
        return [("b", N, False)]

    def numeric_terminal(self, vu, vc, layout, n, Wterm=None) -> tuple:
        """The bound of :meth:`terminal` on ``v = vu u + vc``: rows and the bound as ``(g, h)``, ``g x + h``."""
        N, nu_ = vu.shape
        out = []
        g = np.zeros(n)
        i = layout["b"][0]
        for sgn in (1.0, -1.0):                                    # +-v <= b
            G = np.zeros((N, n))
            G[:, :nu_] = sgn * vu
            G[:, i:i + N] = -np.eye(N)
            out.append((G, -sgn * vc))
        g[i:i + N] = 1.0
        return out, [], (g, 0.0)


class LinfDistance:
    """``s_j >= sqrt(k) ||d_j||_inf >= ||d_j||_2`` with ``-t_j 1 <= d_j <= t_j 1``, ``s_j >= sqrt(k) t_j``."""

    name = "linf"

    def constraints(self, D, s) -> tuple[list, list]:
        k, T = D.shape
        t = cp.Variable(T, name="max_dist")                   # t_j >= ||d_j||_inf
        tt = np.ones((k, 1)) @ cp.reshape(t, (1, T), order="C")
        return [D <= tt, -tt <= D, s >= norm_factor("linf", k) * t], [t]

    def least(self, D) -> np.ndarray:
        return norm_factor("linf", D.shape[0]) * np.abs(D).max(axis=0)

    def terminal(self, v) -> tuple:
        tau = cp.Variable(name="max_terminal")
        return norm_factor("linf", v.shape[0]) * tau, [v <= tau, -tau <= v], [tau]

    def numeric_vars(self, k: int, T: int) -> list:
        return [("t", T, False)]

    def numeric_rows(self, Mz, c, layout, n, const=None) -> tuple[list, list]:
        """The bounds of :meth:`constraints` as rows ``G x <= h`` (``d_j = Mz_j u + c_j``).

        ``const(name, make)``, when given, keeps the constant block made by
        ``make`` from step to step (the controller's cache of constant blocks).
        """
        T, k, nu_ = Mz.shape
        D, d = Mz.reshape(k * T, nu_), c.ravel()                    # row j k + i: entry i of d_j
        i_s, it = layout["s"][0], layout["t"][0]
        make = lambda: np.kron(np.eye(T), np.ones((k, 1)))         # noqa: E731
        K = make() if const is None else const("ones_blk", make)
        out = []
        for sgn in (1.0, -1.0):                                    # +-d_ij <= t_j
            G = np.zeros((k * T, n))
            G[:, :nu_] = sgn * D
            G[:, it:it + T] = -K
            out.append((G, -sgn * d))
        G = np.zeros((T, n))                                       # sqrt(k) t_j <= s_j
        G[:, it:it + T] = norm_factor("linf", k) * np.eye(T)
        G[:, i_s:i_s + T] = -np.eye(T)
        out.append((G, np.zeros(T)))
        return out, []

    def numeric_terminal_vars(self, N: int) -> list:
        return [("tau", 1, False)]

    def numeric_terminal(self, vu, vc, layout, n, Wterm=None) -> tuple:
        N, nu_ = vu.shape
        out = []
        g = np.zeros(n)
        i = layout["tau"][0]
        for sgn in (1.0, -1.0):                                    # +-v <= tau
            G = np.zeros((N, n))
            G[:, :nu_] = sgn * vu
            G[:, i] = -1.0
            out.append((G, -sgn * vc))
        g[i] = norm_factor("linf", N)
        return out, [], (g, 0.0)


#: The distance parts by name.
DISTANCES = {"l2": L2Distance, "l1": L1Distance, "linf": LinfDistance}
