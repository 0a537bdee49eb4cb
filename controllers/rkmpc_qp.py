r"""``rkmpc-qp``: the sound RK-MPC as a quadratic program, solved by a warm-started OSQP.

The paper's conclusion proposes it: "formulating [(18)] as a quadratic program
instead of the second-order cone program after replacing the 2-norms with
1-norms". This module does that for the sound controller
(:class:`~controllers.rkmpc.RobustKoopmanMPC`, ``rkmpc``), keeping every
other part of it (tube weights ``W``, Lipschitz options, online refit,
offset-free steady state, slack layers, fallbacks): only the two
second-order-cone constraints of its problem change. Those are the Lipschitz
tube's distance part (:mod:`controllers.distance`): ``rkmpc`` holds the exact
2-norm one, this controller the polyhedral one of its ``norm``; what it adds
on its own is OSQP's warm start and iteration budget.

The bound
---------
The tube of :mod:`controllers.tube` needs, for ``j = 0..T-1``,

    s_j >= ||d_j||_2,      d_j = [S_j; u_j] - z_j^tr in R^k,  k = N + m,

and its back-offs ``Gamma = W s`` have ``W >= 0`` elementwise, so *any*
larger ``s`` gives back-offs at least as large: a sound tube, never a less safe one.

**Proposition.** For every ``d in R^k``:
(i) ``||d||_2 <= ||d||_1``;  (ii) ``||d||_2 <= sqrt(k) ||d||_inf``.

*Proof.* (i) ``||d||_1^2 = (sum_i |d_i|)^2 = sum_i d_i^2 + sum_{i != l} |d_i||d_l|
>= sum_i d_i^2 = ||d||_2^2``, and both norms are nonnegative.
(ii) ``||d||_2^2 = sum_i d_i^2 <= sum_i max_l d_l^2 = k ||d||_inf^2``.  QED.

Both are tight: (i) for ``d = e_1``, (ii) for ``d = (1, ..., 1)``, so no
smaller factor is valid for all ``d``. (Without the ``sqrt(k)`` the inf-norm
is *not* an upper bound: ``d = (1, ..., 1)`` has ``||d||_inf = 1 < sqrt(k)``.)

**Corollary (soundness, conservativeness).** Write the constraints as linear
ones with auxiliary variables:

* ``norm="l1"``:   ``-a_j <= d_j <= a_j`` (elementwise), ``s_j >= 1' a_j``;
  any feasible point has ``s_j >= sum_i |d_ij| = ||d_j||_1 >= ||d_j||_2``.
* ``norm="linf"``: ``-t_j 1 <= d_j <= t_j 1``, ``s_j >= sqrt(k) t_j``;
  any feasible point has ``s_j >= sqrt(k) ||d_j||_inf >= ||d_j||_2``.

So the ``(S, u, s, slacks)`` part of every feasible point of the QP is
feasible for the SOCP of ``rkmpc`` (same cost, same other constraints): the
QP's feasible set is a subset of the SOCP's, its optimal cost is at least the
SOCP's, and every back-off ``W s`` it plans is a valid back-off of the tube
proposition. For one plan ``(S, u)`` the least admissible ``s`` grows from
``||d_j||_2`` to ``||d_j||_1`` (at most ``sqrt(k)`` times larger) or
``sqrt(k) ||d_j||_inf`` (at most ``sqrt(k)`` times larger too), which is the
price: more conservative back-offs, earlier fallbacks.

Which norm is tighter depends on how ``d_j`` spreads over its ``k``
coordinates: concentrated in one coordinate, l1 is exact and
``sqrt(k) linf`` is ``sqrt(k)`` times too large; spread evenly, it is the
other way round. Measured on ``configs/duffing_paper.yaml`` (``k = 12``,
10 seeds, the SOCP's own plans): ``||d||_1 / ||d||_2`` averages 3.1 (its
maximum is ``sqrt(12) = 3.46``) while ``sqrt(k) ||d||_inf / ||d||_2``
averages 1.45: the delayed copies of a Hankel lifting differ from the data
point by similar amounts, so the inf-norm bound is the less conservative
one there.

The optional terminal ellipsoid constraint ``||P^(1/2)(S_T - psi_st)||_2 +
W_term s <= 1`` is replaced the same way (``||v||_2 <= ||v||_1``, resp.
``<= sqrt(N) ||v||_inf``), with the same argument.

Solving
-------
Each layer's QP is emitted from numpy (``formulation: numeric``, default;
:meth:`RobustKoopmanMPC.layer_data` with the bounds below as rows) and
goes to OSQP by default through :class:`controllers.solvers.OSQPSolver`: one
``osqp.OSQP`` object per layer, set up once, per step only ``q, l, u`` and
the values of ``A`` (and ``P`` if it changed) pushed with ``OSQP.update``.
The CVXPY formulations (``formulation: cvxpy`` / ``sparse`` / ``condensed``)
are solved by ``problem.solve``, which offers no way to give OSQP a warm
start of one's own: ``warm_start`` then only says whether CVXPY's own
(previous solution) warm start is used (``"none"``: not).

Warm start (``warm_start``): ``"shifted"`` (default) starts OSQP's primal
from the last applied plan shifted by one step (``u_0..u_{T-1} <-
u_1..u_{T-1}, u_{T-1}``; for the layer that answered last also its
distances, auxiliaries and slacks), the other primal entries from that
layer's last optimal solution, and the **duals from zero**; ``"previous"``
from the layer's last optimal primal and dual solution (after an unsolved
one: OSQP's own last iterate); ``"none"`` from zero. Other solvers (``solver="CLARABEL"``, ...) work too;
only OSQP warm-starts. ``solver="DAQP"`` (a dense dual active-set solver,
called natively) is the fastest here: 1.1 ms per Duffing step against 2.3
with OSQP, 0.2 ms of it in the solver (README, solve times); it needs no
budget, an active-set method settles infeasibility in tens of iterations.

Iteration budget: OSQP's options default to ``{"max_iter": 500}``
(``solver: {name: OSQP, options: {...}}`` overrides it). A layer stopped by the budget
(status ``user_limit``) counts as unsolved, like an infeasible one, and the
next layer answers, so a step never waits for OSQP's infeasibility detection.

Defaults, as measured (``configs/duffing_paper.yaml``, seeds 0-2 for
iterations and seeds 0-19 for the closed loop, both cases; OSQP 1.1.3):

* the robust layer is infeasible at about one step in five; OSQP needs
  1,700-1,900 iterations on average (up to 10,000, i.e. 70-130 ms) to
  certify that, against 60-110 for a feasible one. With the 500-iteration
  budget the step's maximum fell from 109 ms to 16 ms (case 2), the mean
  from 10.4 ms to 3.6 ms, and no run violated a constraint or missed the
  target (20/20 reached in both cases, as without the budget);
* dual warm starts hurt: with the budget, starting from the last duals
  (``"previous"``) left 241 of 480 robust solves at the budget, against 101
  starting the duals from zero (the 101 are essentially the ~107 infeasible
  ones Clarabel certifies on the same steps);
* ``norm="linf"`` (default): with ``"l1"`` case 2 reached the target in
  11/20 runs (mean 18.6 ms per step) against 20/20 (10.4 ms) with
  ``"linf"`` (OSQP, one problem for all layers), and in 3/20 against 20/20
  with DAQP and one problem per layer, as the distance ratios above predict.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .distance import norm_factor
from .rkmpc import RobustKoopmanMPC
from .solvers import SolverSettings

__all__ = ["QPRobustKoopmanMPC", "norm_factor"]

NORMS = ("l1", "linf")

#: Default OSQP options of ``rkmpc-qp`` (module docstring, "Iteration budget").
OSQP_BUDGET = {"max_iter": 500}
WARM_STARTS = ("shifted", "previous", "none")


class QPRobustKoopmanMPC(RobustKoopmanMPC):
    """Sound RK-MPC with polyhedral distance bounds: a QP (see the module docstring).

    Parameters (besides those of :class:`~controllers.rkmpc.RobustKoopmanMPC`)
    ------------------------------------------------------------------------
    norm : {"linf", "l1"}
        Bound ``s_j >= sqrt(k) ||d_j||_inf`` (default) or ``s_j >= ||d_j||_1`` (both imply ``s_j >= ||d_j||_2``).
    warm_start : {"shifted", "previous", "none"}
        How OSQP is started each step (module docstring); ``"none"`` sets the
        solver settings' ``warm_start`` to false (settings with ``warm_start:
        false`` and another strategy are an error).
    solver : str, mapping or :class:`~controllers.solvers.SolverSettings`
        Default ``"OSQP"``, its options over :data:`OSQP_BUDGET` (``max_iter`` 500).
    qp_solver : str, mapping, :class:`~controllers.solvers.SolverSettings` or None
        Default ``None``: every layer is a QP, solved by ``solver``.
    tube : {"lipschitz", "conformal"}
        Default ``"lipschitz"``: the Lipschitz tube with the polyhedral distance bound is this variant.
    """

    name = "rkmpc-qp"

    def __init__(self, *, norm: str = "linf", warm_start: str = "shifted", solver="OSQP",
                 qp_solver=None, tube: str = "lipschitz", **rkmpc_params):
        if norm not in NORMS:
            raise ValueError(f"norm: expected one of {list(NORMS)}, got {norm!r}")
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start: expected one of {list(WARM_STARTS)}, got {warm_start!r}")
        settings = SolverSettings.parse(solver, "solver", "OSQP")
        if settings.name == "OSQP":
            settings = settings.with_default_options(OSQP_BUDGET)
        if warm_start == "none":
            settings = replace(settings, warm_start=False)
        elif not settings.warm_start:
            raise ValueError(f"solver.warm_start: false contradicts warm_start {warm_start!r} (OSQP started from "
                             f"the {warm_start} plan); give warm_start: none to start from zero")
        # every layer is a QP here (qp_solver None: ``solver`` solves them all); the Lipschitz tube in the
        # linf/l1 distance is what this variant is. Keywords only: the others are those of RobustKoopmanMPC
        super().__init__(solver=settings, qp_solver=qp_solver, tube=tube, **rkmpc_params)
        self.norm, self.warm_start = norm, warm_start

    # ---------------------------------------------------------------- build
    def _build(self, task) -> None:
        super()._build(task)                       # the layers of rkmpc, with the bounds below
        self._numeric_last = {}                    # per layer: (x, layout) of its last optimal numeric solve
        for lp in self.layers_.values():
            if self.solver.name == "OSQP" and not lp.problem.is_qp():
                raise RuntimeError(f"rkmpc-qp: the problem of layer {lp.layer!r} is not a QP")

    def _distance_norm(self) -> str:
        return self.norm           # the polyhedral distance part (controllers.distance): every layer a QP

    # ---------------------------------------------------------------- online
    def _before_solve(self, lp, psi) -> None:
        """Numeric path with OSQP: the warm start of ``warm_start`` (module docstring)."""
        if not self.numeric:
            return
        solver = self._numeric_solvers.get(lp.layer)
        if solver is None or solver.settings.name != "OSQP" or solver.shape is None:
            return   # the first solve of a layer starts from zero
        last = self._numeric_last
        if self.warm_start == "none":
            solver.warm_start(x=np.zeros(solver.shape[0]), y=np.zeros(solver.shape[1]))
        elif self.warm_start == "shifted":
            self._shifted_warm_start(solver, lp, psi, last.get(lp.layer))
        elif last.get(lp.layer) is not None and solver.last_y is not None:
            # "previous": the layer's last optimal primal and dual solution (else OSQP's own last iterate)
            solver.warm_start(x=last[lp.layer][0], y=solver.last_y)

    def _solve_layer(self, lp, psi):
        out = super()._solve_layer(lp, psi)
        if self.numeric:
            _, res, layout = self._numeric_answer
            self._numeric_last[lp.layer] = (res.x, layout) if res.status == "optimal" else None
        return out

    def _shifted_warm_start(self, solver, lp, psi, last) -> None:
        """Start ``lp`` from the last answered plan shifted by one step, duals from zero (module docstring)."""
        answered = getattr(self, "_answered", None)
        n, m_rows = solver.shape
        if self.plan_ is None or self.plan_age_ != 0 or answered is None:
            solver.warm_start(y=np.zeros(m_rows))
            return
        x0 = np.zeros(n) if last is None else last[0].copy()
        layout = self._numeric_answer[2] if last is None else last[1]
        i, j = layout["u"]
        x0[i:j] = np.concatenate([self.plan_[:, 1:], self.plan_[:, -1:]], axis=1).ravel(order="F")
        if answered is lp and last is not None:   # its own distances, auxiliaries and slacks, shifted in time
            T = self.horizon
            for name, (a, b) in layout.items():
                if name == "u" or b - a <= 1:
                    continue
                cols = T - 1 if name == "sig" else T      # sig: the soft-tube slack of steps 2..T
                rows = (b - a) // cols
                if name == "b":        # the terminal bound's (N,) vector: shifted along its only axis, as before
                    val = x0[a:b]
                    x0[a:b] = np.concatenate([val[1:], val[-1:]])
                    continue
                val = x0[a:b].reshape((rows, cols), order="F")
                x0[a:b] = np.concatenate([val[:, 1:], val[:, -1:]], axis=1).ravel(order="F")
        solver.warm_start(x=x0, y=np.zeros(m_rows))

    def run_info(self) -> dict:
        info = super().run_info()
        info.update({"norm": self.norm, "warm_start": self.warm_start})
        return info
