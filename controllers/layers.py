"""The condensed problems of the tube MPC's layers, emitted from numpy (the numeric problem layer of ``rkmpc``).

One part with one contract: given the task, the horizon and this step's
numbers (:class:`LayerNumbers`), :meth:`TubeLayers.data` returns the problem
of one fallback layer as :class:`~controllers.solvers.QPData` (no cone) or
:class:`~controllers.solvers.ConeData` (second-order cones of the Lipschitz
tube's distances or its terminal ellipsoid), with the layout of the decision
vector. It knows nothing of models, calibration or solvers: the controller
(:class:`~controllers.rkmpc.RobustKoopmanMPC`) computes the numbers
(prediction matrices, condensed cost, back-offs, distances' anchor points)
and hands the data to a solver of :mod:`controllers.solvers`; CVXPY stays
the reference for the same problems (``formulation: cvxpy``, and the tests
that compare both on recorded states).

The layers (``rkmpc``'s module docstring, item 7) and the constraints each holds,
with the surrogate states eliminated, ``vec(S) = free + pred vec(U)``:

==============  =============================================================
``""``          (6d), the state rows tightened by ``Gamma`` at every step (12)
``tube-prefix`` as ``""`` with the back-offs zeroed after the first ``K``
                steps (the numbers' ``gamma_pre`` / ``W_pre``), no terminal
                constraint
``soft-tube``   (6d), untightened state rows hard, tightened rows hard at
                step 1 and with slack ``sig >= 0`` (exact L1 penalty) after
``elastic-tube`` (6d), untightened state rows hard, tightened rows with slack
                ``sig_e >= 0`` (exact L1 penalty) at every step
``nominal``     (6d), untightened state rows hard
``soft``        (6d), untightened state rows with slack ``nu >= 0`` (exact L1
                penalty)
==============  =============================================================

The back-offs: ``Gamma = gamma`` (calibrated tube, response / empirical
shapes), ``gamma + W s`` (calibrated tube, incremental shape, with ``s_j >=
||([S_j; u_j] - z_prev) / scale||_inf`` as ``2 (N + m)`` rows per step) or
``W s`` (Lipschitz tube, with ``s_j >= ||[S_j - psi_tr_j; u_j - u_tr_j]||``
in the norm of its distance part, :mod:`controllers.distance`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solvers import ConeData, QPData

__all__ = ["TUBE_LAYERS", "LayerNumbers", "TubeLayers", "largest_feasible", "pair_certificate"]

#: The layers whose state rows carry the tube.
TUBE_LAYERS = ("", "tube-prefix", "soft-tube", "elastic-tube")

#: The tube layers whose tube is (partly) soft: they also hold the untightened state rows hard.
SOFT_TUBE_LAYERS = ("soft-tube", "elastic-tube")


@dataclass
class LayerNumbers:
    """This step's numbers of the layer problems (what the controller's ``Parameter`` s hold).

    Parameters
    ----------
    pred, free : ndarray
        The prediction matrix ``(N (T+1), m T)`` and free response ``(N (T+1),)``:
        ``vec(S) = free + pred vec(U)``.
    hessian, gradient, cost0 : ndarray, ndarray, float
        The condensed tracking cost ``u' H u + f' u + c0`` (``rkmpc``'s ``_set_hessian``).
    gamma, W : ndarray or None
        The tube's constant back-offs ``(n_s, T)`` (calibrated tube) and the
        weights ``(n_s T, T)`` of the distances ``s`` (incremental shape,
        Lipschitz tube); ``None`` where the tube has none.
    gamma_pre, W_pre : ndarray or None
        The same for the ``tube-prefix`` layer (zero after its ``K`` steps).
    z_prev, scale : ndarray or None
        Incremental shape: the point ``z_{t-1}`` the distances are measured
        from, and the data scale per coordinate.
    psi_tr, u_tr : ndarray or None
        Lipschitz tube: the data points ``(N, T)``, ``(m, T)`` the distances
        are measured to.
    terminal : tuple or None
        Lipschitz tube with a certified ellipsoid: ``(P^(1/2), psi_st,
        Wterm)``; ``None``: no terminal constraint.
    """

    pred: np.ndarray
    free: np.ndarray
    hessian: np.ndarray
    gradient: np.ndarray
    cost0: float
    gamma: np.ndarray | None = None
    W: np.ndarray | None = None
    gamma_pre: np.ndarray | None = None
    W_pre: np.ndarray | None = None
    z_prev: np.ndarray | None = None
    scale: np.ndarray | None = None
    psi_tr: np.ndarray | None = None
    u_tr: np.ndarray | None = None
    terminal: tuple | None = None


class TubeLayers:
    """The condensed problem of each layer of a tube MPC, from numpy (module docstring).

    Parameters
    ----------
    task : Task
        Its state rows ``P x <= q`` and input set ``H u <= g``.
    C : ndarray (n, N)
        The output map of the lifted state.
    n_inputs, horizon : int
        ``m`` and ``T``.
    tube : {"conformal", "lipschitz"}
        Which back-offs the tube layers carry.
    distance : Distance or None
        The Lipschitz tube's distance part (:mod:`controllers.distance`).
    tube_penalty, slack_penalty : float
        The exact L1 penalties of ``sig`` / ``sig_T`` (``soft-tube``), ``sig_e``
        (``elastic-tube``) and ``nu`` (``soft``).

    The constant blocks (task and horizon only) are made once per instance
    (:meth:`const`); a new task or fit makes a new instance.
    """

    def __init__(self, task, C, n_inputs: int, horizon: int, tube: str, distance=None, *,
                 tube_penalty: float, slack_penalty: float):
        self.task, self.C, self.n_in, self.horizon = task, C, int(n_inputs), int(horizon)
        self.tube, self.distance = tube, distance
        self.tube_penalty, self.slack_penalty = tube_penalty, slack_penalty
        self._consts: dict = {}
        self._structures: dict = {}   # layer -> _Structure (made again when the model or W changes)

    def const(self, name: str, make):
        """A constant block of the problem data (task and horizon only), made once.

        Read-only: callers copy it into their own arrays (``G[:, :k] = ...``)
        or use it as an operand, never write into it.
        """
        cache = self._consts
        if name not in cache:
            cache[name] = make()
        return cache[name]

    def data(self, layer: str, nums: LayerNumbers):
        """The problem of ``layer`` as numeric data: ``(QPData or ConeData, layout)``.

        Decision vector ``x = [vec(U); s; aux; slacks]`` (``layout`` names the
        slices):

        * cost: ``u' H u + f' u + c0`` plus the exact L1 penalties
          ``slack_penalty sum(nu)`` (``soft``) and ``tube_penalty sum(sig)
          (+ sig_T)`` (``soft-tube``; ``sum(sig_e)``, ``elastic-tube``);
        * ``H u_t <= g`` (6d); the state rows ``X = (I_T kron P C)(free[N:] +
          pred[N:] u)`` against ``q``, tightened by ``Gamma`` in the tube
          layers (12): ``Gamma = W s`` (Lipschitz), ``gamma`` (+ ``W s``
          with the incremental shape), the first step hard and the rest with
          slack ``sig >= 0`` (``soft-tube``), every step with slack ``sig_e >=
          0`` (``elastic-tube``; both also hold the untightened rows hard), or
          with slack ``nu >= 0`` (``soft``);
        * distances (Lipschitz tube, the distance part's ``numeric_rows``): ``s_j >=
          ||[S_j - psi_tr_j; u_j - u_tr_j]||``; incremental shape: ``s_j >=
          ||([S_j; u_j] - z_prev) / scale||_inf`` as ``2 (N + m)`` rows each;
          ``s >= 0``;
        * terminal ellipsoid (Lipschitz tube): ``||P^(1/2)(S_T - psi_st)||_2 +
          Wterm' s <= 1 (+ sig_T)``.
        """
        fl = self._flags(layer, nums)
        if fl.tube:          # the Lipschitz tube's distance rows mix matrix and vector parts: made whole
            return self._assemble(layer, nums, fl)
        st = self._structure(layer, nums, fl)
        f = st.f.copy()
        f[:self.n_in * self.horizon] = nums.gradient
        h = np.concatenate(self._rhs(layer, nums, fl))
        return QPData(st.H, f, st.G, st.l, h, lb=st.lb, c0=float(nums.cost0)), st.layout

    def prepare(self, layer: str, nums: LayerNumbers) -> None:
        """Make the matrix of ``layer`` for these numbers now, so that :meth:`data` only fills the right side.

        For a controller's update after a model refresh (its ``observe``,
        after the step): the next :meth:`data` call with the same ``pred``,
        weights, scale and Hessian reuses it. Lipschitz-tube layers are made
        whole at every call; for them this does nothing.
        """
        fl = self._flags(layer, nums)
        if not fl.tube:
            self._structure(layer, nums, fl)

    # the parts of :meth:`data`: which constraints a layer holds, its variables, its rows' matrix and right side
    def _flags(self, layer: str, nums: LayerNumbers) -> "_Flags":
        n_s = self.task.P.shape[0]
        conformal = self.tube == "conformal" and layer in TUBE_LAYERS and n_s > 0
        has_terminal = nums.terminal is not None
        tube = self.tube == "lipschitz" and layer in TUBE_LAYERS and (n_s > 0 or has_terminal)
        incremental = conformal and nums.z_prev is not None
        return _Flags(conformal=conformal, tube=tube, incremental=incremental,
                      terminal=tube and has_terminal and layer != "tube-prefix",
                      prefix=layer == "tube-prefix")     # the tube's numbers zeroed after the first K steps

    def _layout(self, layer: str, fl: "_Flags") -> tuple[dict, int, list]:
        """``(layout, n, nonneg)``: the slices of the decision vector, its size and its nonnegative parts."""
        n_in, T = self.n_in, self.horizon
        N, n_s = self.C.shape[1], self.task.P.shape[0]
        nu_ = n_in * T
        layout, n = {"u": (0, nu_)}, nu_
        nonneg = []

        def add(name, size, sign=True):
            nonlocal n
            layout[name] = (n, n + size)
            if sign:
                nonneg.append(name)
            n += size

        if fl.tube or fl.incremental:
            add("s", T)
        if fl.tube:
            for name, size, sign in self.distance.numeric_vars(N + n_in, T):
                add(name, size, sign)
        if n_s and layer == "soft-tube" and T > 1:
            add("sig", n_s * (T - 1))
        if n_s and layer == "elastic-tube":
            add("sig_e", n_s * T)
        if n_s and layer == "soft":
            add("nu", n_s * T)
        if fl.terminal and layer != "":
            add("sig_T", 1)
        if fl.terminal:
            for name, size, sign in self.distance.numeric_terminal_vars(N):
                add(name, size, sign)
        return layout, n, nonneg

    def _Mz(self, pred) -> np.ndarray:
        """``[S_j; u_j] = Mz_j u + cz_j``, ``j = 0..T-1``: the input map ``(T, N + m, m T)``."""
        N, nu_, T = self.C.shape[1], self.n_in * self.horizon, self.horizon
        return np.concatenate([pred[:T * N].reshape(T, N, nu_),
                               self.const("eye_u", lambda: np.eye(nu_).reshape(T, self.n_in, nu_))], axis=1)

    def _cz(self, free) -> np.ndarray:
        """The constant part ``cz`` ``(T, N + m)`` of :meth:`_Mz`."""
        N, T = self.C.shape[1], self.horizon
        return np.concatenate([free[:T * N].reshape(T, N), np.zeros((T, self.n_in))], axis=1)

    def _n_rows(self, layer: str, fl: "_Flags") -> int:
        """The number of rows :meth:`_matrix_rows` makes."""
        T, n_s = self.horizon, self.task.P.shape[0]
        tight = layer in TUBE_LAYERS and (fl.conformal or fl.tube)
        count = self.task.H.shape[0] * T
        if n_s:
            count += n_s * T * (2 if layer in SOFT_TUBE_LAYERS and tight else 1)
        if fl.incremental:
            count += 2 * (self.C.shape[1] + self.n_in) * T
        return count

    def _matrix_rows(self, layer: str, nums: LayerNumbers, fl: "_Flags", layout: dict, n: int,
                     out: np.ndarray | None = None) -> list:
        """The matrix blocks of the rows (6d), the state rows and the incremental distances, in order.

        With ``out`` (zeros, :meth:`_n_rows` by ``n``) the blocks are its
        consecutive row slices, filled in place: the stacked matrix without a copy.
        """
        task, C = self.task, self.C
        n_in, T = self.n_in, self.horizon
        N = C.shape[1]
        nu_ = n_in * T
        P, Hin = task.P, task.H
        n_s = P.shape[0]
        pred = nums.pred
        G_rows = []
        at = 0

        def rows(n_rows):
            nonlocal at
            G = np.zeros((n_rows, n)) if out is None else out[at:at + n_rows]
            at += n_rows
            G_rows.append(G)
            return G

        G = rows(Hin.shape[0] * T)                                                # (6d): H u_t <= g
        G[:, :nu_] = self.const("H_blk", lambda: np.kron(np.eye(T), Hin))
        if n_s:
            PC = self.const("PC", lambda: P @ C)
            Xu = np.matmul(PC, pred[N:].reshape(T, N, nu_)).reshape(n_s * T, nu_)   # vec_F(X) = Xu u + Xc
            W = None
            if fl.incremental or fl.tube:
                W = nums.W_pre if fl.prefix else nums.W
            tight = layer in TUBE_LAYERS and (fl.conformal or fl.tube)
            if layer in SOFT_TUBE_LAYERS and tight:
                G = rows(n_s * T)                         # untightened, hard
                G[:, :nu_] = Xu
            G = rows(n_s * T)
            G[:, :nu_] = Xu
            if tight:
                if W is not None:
                    i, j = layout["s"]
                    G[:, i:j] = W
                if layer == "soft-tube" and T > 1:
                    i, j = layout["sig"]
                    G[n_s:, i:j] = -np.eye(n_s * (T - 1))
                if layer == "elastic-tube":
                    i, j = layout["sig_e"]
                    G[:, i:j] = -np.eye(n_s * T)
            if layer == "soft":
                i, j = layout["nu"]
                G[:, i:j] = -np.eye(n_s * T)
        if fl.incremental:
            # |([S_j; u_j] - z_prev) / scale| <= s_j, entrywise
            k = N + n_in
            inv = 1.0 / nums.scale
            D = (self._Mz(pred) * inv[None, :, None]).reshape(k * T, nu_)
            K = self.const("ones_blk", lambda: np.kron(np.eye(T), np.ones((k, 1))))
            i, j = layout["s"]
            for sgn in (1.0, -1.0):
                G = rows(k * T)
                G[:, :nu_] = sgn * D
                G[:, i:j] = -K
        return G_rows

    def _rhs(self, layer: str, nums: LayerNumbers, fl: "_Flags") -> list:
        """The right sides of :meth:`_matrix_rows`' rows, in the same order (what changes at every step)."""
        task, C = self.task, self.C
        T = self.horizon
        N = C.shape[1]
        P, q, g = task.P, task.q, task.g
        n_s = P.shape[0]
        h_rows = [self.const("g_T", lambda: np.tile(g, T))]
        if n_s:
            PC = self.const("PC", lambda: P @ C)
            Xc = (PC @ nums.free[N:].reshape(T, N).T).ravel(order="F")
            qT = self.const("q_T", lambda: np.tile(q, T))
            gam_c = np.zeros(n_s * T)
            if fl.conformal:
                gam_c = (nums.gamma_pre if fl.prefix else nums.gamma).ravel(order="F")
            tight = layer in TUBE_LAYERS and (fl.conformal or fl.tube)
            if layer in SOFT_TUBE_LAYERS and tight:
                h_rows.append(qT - Xc)
            h = qT - Xc
            if tight:
                h = h - gam_c
            h_rows.append(h)
        if fl.incremental:
            inv = 1.0 / nums.scale
            d = ((self._cz(nums.free) - nums.z_prev[None, :]) * inv[None, :]).ravel()
            for sgn in (1.0, -1.0):
                h_rows.append(-sgn * d)
        return h_rows

    def _cost(self, nums: LayerNumbers, layout: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(H, f)`` of the decision vector: the condensed cost and the exact penalties of the slacks."""
        nu_ = self.n_in * self.horizon
        H = np.zeros((n, n))
        H[:nu_, :nu_] = 2.0 * nums.hessian
        f = np.zeros(n)
        f[:nu_] = nums.gradient
        for name, pen in (("sig", self.tube_penalty), ("sig_e", self.tube_penalty), ("nu", self.slack_penalty),
                          ("sig_T", self.tube_penalty)):
            if name in layout:
                i, j = layout[name]
                f[i:j] = pen
        return H, f

    @staticmethod
    def _lower(n: int, layout: dict, nonneg: list) -> np.ndarray:
        lb = np.full(n, -np.inf)
        for name in nonneg:
            i, j = layout[name]
            lb[i:j] = 0.0
        return lb

    def _structure(self, layer: str, nums: LayerNumbers, fl: "_Flags") -> "_Structure":
        """The layer's matrix, Hessian, bounds and layout: made again only when the model or the tube's weights change.

        They depend on ``pred``, on the weights ``W`` of the layer (the
        prefix copy for ``tube-prefix``), on the data scale and on the
        Hessian, which the controller changes only at a model refresh or a
        new threshold (in its update, after the step), never in place: the
        arrays themselves are the key (``is``). The matrix and Hessian handed
        out are shared by the calls that hit: the solvers of
        :mod:`controllers.solvers` never write into their data (DAQP's
        ``solve`` needs writable buffers, so they are not flagged read-only).
        """
        W = (nums.W_pre if fl.prefix else nums.W) if fl.incremental else None
        key = (nums.pred, W, nums.scale, nums.hessian)
        hit = self._structures.get(layer)
        if hit is not None and hit.flags == fl and all(a is b for a, b in zip(hit.key, key)):
            return hit
        layout, n, nonneg = self._layout(layer, fl)
        G = self._from_robust(layer, nums, fl, layout, n)
        if G is None:
            G = np.zeros((self._n_rows(layer, fl), n))
            self._matrix_rows(layer, nums, fl, layout, n, out=G)
        H, f = self._cost(nums, layout, n)
        st = _Structure(key=key, flags=fl, G=G, H=H, f=f, lb=self._lower(n, layout, nonneg),
                        l=np.full(G.shape[0], -np.inf), layout=layout)
        self._structures[layer] = st
        return st

    def _from_robust(self, layer: str, nums: LayerNumbers, fl: "_Flags", layout: dict, n: int):
        """The matrix of a fallback layer as a copy of the robust layer's kept one, where it is a part of it.

        ``tube-prefix`` differs from ``""`` only in the weights of its state
        rows (``W_pre`` for ``W``); ``nominal`` is the rows (6d) and the state
        rows of ``""`` restricted to the inputs. Both hold when the robust
        matrix was made for the same prediction matrix, scale and Hessian and
        for the same shape (flags); else ``None`` (made from scratch). The
        entries are the same numbers a fresh build writes.
        """
        robust = self._structures.get("")
        if robust is None or robust.key[0] is not nums.pred or robust.key[2] is not nums.scale:
            return None
        T, n_s = self.horizon, self.task.P.shape[0]
        r0, nu_ = self.task.H.shape[0] * T, self.n_in * T
        if layer == "tube-prefix" and robust.flags == _Flags(fl.conformal, fl.tube, fl.incremental, fl.terminal, False) \
                and not fl.tube and robust.layout == layout:
            G = robust.G.copy()
            if fl.incremental and n_s:
                i, j = layout["s"]
                G[r0:r0 + n_s * T, i:j] = nums.W_pre
            return G
        if layer == "nominal" and n == nu_ and not robust.flags.tube:
            return robust.G[:r0 + n_s * T, :nu_].copy()
        return None

    def _assemble(self, layer: str, nums: LayerNumbers, fl: "_Flags"):
        """The whole problem of a Lipschitz-tube layer (distance rows, terminal ellipsoid), made at every call."""
        N, T = self.C.shape[1], self.horizon
        pred, free = nums.pred, nums.free
        layout, n, nonneg = self._layout(layer, fl)
        G_rows = self._matrix_rows(layer, nums, fl, layout, n)
        h_rows = self._rhs(layer, nums, fl)
        # the distance rows s_j >= ||[S_j - psi_tr_j; u_j - u_tr_j]|| (only Lipschitz-tube layers come here)
        ztr = np.vstack([nums.psi_tr, nums.u_tr]).T               # (T, k)
        lin, cones = self.distance.numeric_rows(self._Mz(pred), self._cz(free) - ztr, layout, n, const=self.const)
        socs = list(cones)
        for G, h in lin:
            G_rows.append(G)
            h_rows.append(h)
        if fl.terminal:
            Ph, psi_st, Wterm = nums.terminal
            vu = Ph @ pred[T * N:(T + 1) * N]                                        # P^(1/2) S_T = vu u + vc
            vc = Ph @ (free[T * N:(T + 1) * N] - psi_st)
            lin, cones, bound = self.distance.numeric_terminal(vu, vc, layout, n, Wterm)
            for G, h in lin:
                G_rows.append(G)
                h_rows.append(h)
            socs += cones
            # bound(x) + Wterm' s <= 1 (+ sig_T):  bound is a row (g_b, h_b) with bound = g_b x + h_b, or the SOC's
            if bound is not None:
                G = np.zeros((1, n))
                G[0] = bound[0]
                i, j = layout["s"]
                G[0, i:j] += Wterm
                if layer != "":
                    G[0, layout["sig_T"][0]] = -1.0
                G_rows.append(G)
                h_rows.append(np.array([1.0 - bound[1]]))
        H, f = self._cost(nums, layout, n)
        c0 = float(nums.cost0)
        G = np.vstack(G_rows)
        h = np.concatenate(h_rows)
        lb = self._lower(n, layout, nonneg)
        if not socs:
            return QPData(H, f, G, np.full(h.shape, -np.inf), h, lb=lb, c0=c0), layout
        bnd = np.isfinite(lb)
        A = [G, -np.eye(n)[bnd]] + [Gs for Gs, _ in socs]
        b = [h, -lb[bnd]] + [hs for _, hs in socs]
        cones = [("nonneg", G.shape[0] + int(bnd.sum()))] + [("soc", hs.shape[0]) for _, hs in socs]
        return ConeData(H, f, np.vstack(A), np.concatenate(b), cones, c0), layout


@dataclass(frozen=True)
class _Flags:
    """Which constraints a layer holds (:meth:`TubeLayers._flags`)."""

    conformal: bool     # the calibrated tube's back-offs on the state rows
    tube: bool          # the Lipschitz tube's distances (and the state rows' W s)
    incremental: bool   # the incremental shape's distances to z_prev
    terminal: bool      # the terminal ellipsoid
    prefix: bool        # the tube-prefix layer's numbers


@dataclass
class _Structure:
    """A layer's cached matrix, Hessian, linear cost without the gradient, bounds and layout (:meth:`TubeLayers._structure`)."""

    key: tuple
    flags: _Flags
    G: np.ndarray
    H: np.ndarray
    f: np.ndarray
    lb: np.ndarray
    l: np.ndarray
    layout: dict


def largest_feasible(probe, lo: int, hi: int, start: int | None = None) -> int:
    """The largest ``K`` in ``(lo, hi)`` with ``probe(K)`` true, or ``lo`` if there is none.

    For the ``tube-prefix`` layer (``rkmpc``'s ``_solve_prefix``): ``probe(K)``
    solves the problem that keeps the tube for ``K`` steps and says whether
    it is feasible. Feasibility must be monotone (true up to some ``K*``,
    false after), which holds there because each larger ``K`` only adds
    constraints. ``lo`` is known feasible (or the floor, ``0``), ``hi``
    known infeasible; ``probe`` is called at most once per ``K``.

    ``start=None``: bisection, ``ceil(log2(hi - lo))`` probes. Otherwise the
    search probes ``start`` (clamped into ``(lo, hi)``) first and gallops
    from it by doubling steps, up while feasible or down while not, then
    bisects the bracket left: 2 probes when ``K*`` is ``start`` or ``start -
    1``, and never more than about twice the bisection's.
    """
    lo, hi = int(lo), int(hi)
    if start is not None and hi - lo > 1:
        g = min(max(int(start), lo + 1), hi - 1)
        if probe(g):
            lo, step = g, 1
            while lo + step < hi:
                if not probe(lo + step):
                    hi = lo + step
                    break
                lo, step = lo + step, 2 * step
        else:
            hi, step = g, 1
            while hi - step > lo:
                if probe(hi - step):
                    lo = hi - step
                    break
                hi, step = hi - step, 2 * step
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if probe(mid):
            lo = mid
        else:
            hi = mid
    return lo


def pair_certificate(widths, base=None, slope=None, s0: float = 0.0) -> np.ndarray:
    """Where a box's two tightened sides already leave no room: ``(T, pairs)``, true where the tube layer is infeasible.

    For a pair of opposite constraint rows ``p_i = -p_k`` (the two sides of
    a box, :func:`~controllers.tube.opposite_row_pairs`, ``widths = q_i +
    q_k``), adding the two tightened constraints of step ``t`` cancels the
    plan: every feasible plan has ``Gamma_{i,t} + Gamma_{k,t} <= q_i + q_k``.
    With ``Gamma = gamma + W s``, ``W >= 0`` and ``s_0`` bounded below by a
    distance of the given ``S_0 = Psi_0`` alone (``s0``), the left side is at
    least ``base + s0 slope``, with ``base = gamma_i + gamma_k`` (``None``:
    no constant part) and ``slope = W[i,t,0] + W[k,t,0]`` (``None``: no
    distance part). Where that exceeds the width (relative and absolute
    margins of ``1e-9``), no plan keeps the tube at step ``t``. Sufficient,
    not necessary: a ``False`` proves nothing.
    """
    if base is None:
        pair_sum = slope * s0
    else:
        pair_sum = base if slope is None else base + s0 * slope
    return pair_sum > widths * (1 + 1e-9) + 1e-9
