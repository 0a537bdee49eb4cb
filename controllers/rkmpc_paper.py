"""RK-MPC as published: Algorithm 1 of the paper, with only the corrections the ERRATA force.

Corrections (each forced, each named where the code applies it):

* **ERRATA 3** - the back-off (15a) uses the training point of the *previous*
  step, ``(Psi_{t-1}^tr, u_{t-1}^tr)``, as its proof (17) does, not the
  printed ``(Psi_t^tr, u_t^tr)``.
* **ERRATA 4** - the cost (13a)/(18) is evaluated on the surrogate trajectory
  (10); the true lifted trajectory is unknown inside the optimiser.
* **ERRATA 6** - Prop. 3's ``r_max`` uses the SafeSet offsets ``q_i`` (the
  printed ``g_i`` is a typo; Appendix C's LP (24) has ``q_i``).
* **ERRATA 7** - with the surrogate uncertainty (19),
  ``eps_t^sur = eps(Psi_t^tr, u_t^tr)``, the term
  ``||eps(Psi^tr, u^tr) - eps^sur||`` of (15) is identically zero; it is omitted.
* **ERRATA 9** - the lifted equilibrium for Prop. 2 is
  ``Psi_st = [x_st, ..., x_st, u_st, ..., u_st]``, with ``u_st`` the model's
  least-squares steady-state input for the target.

Everything else is as printed, including what the ERRATA predict fails:

* ``L_eps`` is the sample lower bound (9) (times ``lipschitz_factor``, 1 by
  default), so the guarantee of Prop. 4/5 does not actually hold (ERRATA 8);
* the deviation bound (15b) multiplies by ``||A||_op + L_eps`` every step
  (ERRATA 12), so the back-offs explode for ``||A||_op > 1``;
* condition (14) is solved as printed once offline (a small SDP); for a
  Hankel model it is infeasible (ERRATA 5: ``||A + BK||_op >= 1`` for every
  ``K``), and then the run reports ``terminal_feasible = False`` and the
  problem is solved *without* the terminal constraint (13b);
* when (18) is infeasible the base class's fallback acts (shifted previous
  plan, then the input set's centre); (19) cannot serve as a fallback since it
  has the constraints of (7) (ERRATA 11).

Per step (Algorithm 1, lines 4-6):

1. solve (19): problem (7) with the cost measured from the current state;
2. for each ``t = 0..T-1`` pick the training transition nearest (Euclidean,
   in ``[Psi; u]``) to (19)'s ``(Psi_t, u_t)`` and set
   ``eps_t^sur = eps_x(Psi_t^tr, u_t^tr)``, eq. (5);
3. solve the SOCP (18): surrogate dynamics (13e), input set (13f), tightened
   state constraints (13g), back-offs (15a) and deviation bounds (15b), the
   terminal ball of Prop. 3 when (14) holds.

If (19) itself is infeasible, the training points are chosen nearest to the
model's rollout of the remaining previous plan (or of the default input).
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np

from .base import SOLVED_STATUSES, StepStats
from .mpc import KoopmanMPC, assign, build_tracking_problem, matrix_sqrt
from .tube import one_step_covered

__all__ = ["PaperRobustKoopmanMPC", "condition_14", "prop3_radius"]


def condition_14(A: np.ndarray, B: np.ndarray, L: float, solver: str = "CLARABEL") -> tuple[float, np.ndarray | None, str]:
    """Minimise the left side of condition (14) over the gain ``K``.

    ``min_K ||A + B K||_op + L max(||K||_op, 1)``, a convex problem (an SDP
    through ``sigma_max``). Prop. 2 needs the optimum to be ``<= 1``.

    Returns
    -------
    value : float
        The minimum found (``inf`` if the solve failed).
    K : ndarray (m, N) or None
        The minimising gain.
    status : str
        Solver status.
    """
    N, m = B.shape
    K = cp.Variable((m, N))
    obj = cp.sigma_max(A + B @ K) + L * cp.maximum(cp.sigma_max(K), 1.0)
    prob = cp.Problem(cp.Minimize(obj))
    try:
        prob.solve(solver=solver)
    except cp.SolverError:
        return float("inf"), None, "solver_error"
    if prob.status not in SOLVED_STATUSES or K.value is None:
        return float("inf"), None, str(prob.status)
    Kv = K.value
    # re-evaluate in numpy: the reported value must not rest on solver tolerance
    value = float(np.linalg.norm(A + B @ Kv, 2) + L * max(np.linalg.norm(Kv, 2), 1.0))
    return value, Kv, str(prob.status)


def prop3_radius(P, q, H, g, C, K, x_st, u_st) -> float:
    """``r_max`` of Prop. 3 with ERRATA 6 applied (``q_i`` in the state term).

    ``r_max = min( min_i (q_i - p_i . x_st) / ||C' p_i||,  min_i (g_i - h_i . u_st) / ||K' h_i|| )``,
    the largest ball about ``Psi_st`` whose image under ``C`` lies in the SafeSet
    and on which ``u = K (Psi - Psi_st) + u_st`` respects ``H u <= g`` (LP (24)).
    A row with a zero norm constrains nothing. Negative if ``x_st`` or ``u_st``
    violate their sets.
    """
    terms = []
    for Mat, offs, lin, G in ((P, q, x_st, C), (H, g, u_st, K)):
        for row, off in zip(Mat, offs):
            nrm = np.linalg.norm(G.T @ row)
            if nrm > 0:
                terms.append((off - row @ lin) / nrm)
    return float(min(terms)) if terms else float("inf")


class PaperRobustKoopmanMPC(KoopmanMPC):
    """RK-MPC as published (Algorithm 1, problem (18)); see the module docstring.

    Parameters (besides those of :class:`~rkmpc_bench.controllers.mpc.KoopmanMPC`)
    ----------------------------------------------------------------------------
    lipschitz_factor : float
        ``L_eps = lipschitz_factor * L_eps^-`` with ``L_eps^-`` the lower bound (9).
        1 reproduces the paper.
    terminal : {"paper", "none"}
        ``"paper"``: use Prop. 2/3's ball when condition (14) holds (it does
        not for Hankel models, see ERRATA 5); ``"none"``: never.
    sdp_solver : str
        Solver for condition (14) (an SDP).
    """

    name = "rkmpc-paper"

    #: The paper's reference path: CVXPY + ECOS (its problems keep their printed form).
    formulations = ("cvxpy",)

    def __init__(self, *, lipschitz_factor: float = 1.0, terminal: str = "paper", sdp_solver: str = "CLARABEL",
                 **koopman_params):
        super().__init__(**koopman_params)   # keywords only: those of KoopmanMPC
        if self.relative:
            # (15b) propagates ||Psi_t - Psi_t^sur|| with the error entering as ||E eps|| = ||eps_x||; with the
            # relative lifting every delayed copy is shifted by the current state, so E = [I; -I; ...; 0] and
            # ||E|| = sqrt(1 + d_x): the printed bound would be too small by that factor. Refused, not patched.
            raise ValueError(
                f"relative: rkmpc-paper implements (15b) as printed, which assumes ||E eps|| = ||eps_x||; the "
                f"relative lifting {list(self.relative)!r} makes ||E|| = sqrt(1 + d_x) = {np.sqrt(1 + self.d_x):.3g}. "
                "Use rkmpc (its tube propagates E exactly) or drop `relative`")
        if not (isinstance(lipschitz_factor, (int, float)) and np.isfinite(lipschitz_factor) and lipschitz_factor > 0):
            raise ValueError(f"lipschitz_factor: expected a positive number, got {lipschitz_factor!r}")
        if terminal not in ("paper", "none"):
            raise ValueError(f"terminal: expected 'paper' or 'none', got {terminal!r}")
        self.lipschitz_factor, self.terminal, self.sdp_solver = float(lipschitz_factor), terminal, str(sdp_solver).upper()

    # --------------------------------------------------------------- offline
    def _fit_extra(self, dataset) -> None:
        m = self.model_
        self.L_lower_ = float(m.lipschitz_lower_bound())
        self.L_eps_ = self.lipschitz_factor * self.L_lower_
        if not np.isfinite(self.L_eps_):
            raise ValueError("L_eps: the Lipschitz estimate (9) is infinite (duplicate training inputs with different errors)")
        if self.terminal == "paper":
            self.cond14_value_, self.K_, self.cond14_status_ = condition_14(m.A_, m.B_, self.L_eps_, self.sdp_solver)
        else:
            self.cond14_value_, self.K_, self.cond14_status_ = float("nan"), None, "skipped"
        self.terminal_feasible_ = bool(self.terminal == "paper" and self.cond14_value_ <= 1.0)

    def _build(self, task) -> None:
        m = self.model_
        A, B, C, E = m.A_, m.B_, m.C_, m.E_
        N, n_in = B.shape
        n, T = C.shape[0], self.horizon
        Qh, Rh = matrix_sqrt(self.Q_), matrix_sqrt(self.R_)
        # (19): the surrogate selection problem = (7) with the cost measured from the current state
        self.selection_ = build_tracking_problem(A, B, C, task.P, task.q, task.H, task.g, Qh, Rh, T)

        L = self.L_eps_
        A_norm = float(np.linalg.norm(A, 2))
        P, q = task.P, task.q
        p_norm = np.linalg.norm(P, axis=1)                 # ||p_i C|| = ||p_i|| since C = [I 0]
        pCA_norm = np.linalg.norm(P @ C @ A, axis=1)        # ||p_i . C A||

        self.psi0_ = cp.Parameter(N, name="psi0")
        self.x_ref_ = cp.Parameter((n, T), name="x_ref")
        self.psi_tr_ = cp.Parameter((N, T), name="psi_tr")
        self.u_tr_ = cp.Parameter((n_in, T), name="u_tr")
        self.eps_sur_ = cp.Parameter((n, T), name="eps_sur")
        U = cp.Variable((n_in, T), name="u")
        S = cp.Variable((N, T + 1), name="psi_sur")        # surrogate trajectory (10)
        Delta = cp.Variable(T + 1, name="delta")             # ||Psi_t - Psi_t^sur|| <= Delta_t
        n_s = P.shape[0]
        cost = cp.sum_squares(Qh @ (C @ S[:, 1:] - self.x_ref_)) + cp.sum_squares(Rh @ U)  # (13a) on the surrogate (ERRATA 4)
        # distance of each (Psi_{t-1}^sur, u_{t-1}) to its training point, t = 1..T
        dist = cp.norm(cp.vstack([S[:, :-1] - self.psi_tr_, U - self.u_tr_]), 2, axis=0)
        cons = [
            S[:, 0] == self.psi0_,
            S[:, 1:] == A @ S[:, :-1] + B @ U + E @ self.eps_sur_,          # (13e)
            task.H @ U <= np.tile(task.g[:, None], (1, T)),                  # (13f)
            Delta[0] == 0,
            Delta[1:] >= L * dist + (A_norm + L) * Delta[:-1],              # (15b), ERRATA 7 term = 0
        ]
        if n_s:
            Gamma = cp.Variable((n_s, T), name="gamma")                      # back-offs Gamma_{i,t}
            cons += [
                P @ C @ S[:, 1:] + Gamma <= np.tile(q[:, None], (1, T)),    # (13g)
                Gamma >= (L * p_norm)[:, None] @ cp.reshape(dist, (1, T), order="C")
                + (pCA_norm + L * p_norm)[:, None] @ cp.reshape(Delta[:-1], (1, T), order="C"),  # (15a), ERRATA 3
            ]
            self.Gamma_ = Gamma
        else:
            self.Gamma_ = None
        self.psi_st_ = cp.Parameter(N, name="psi_st")
        self.r_max_ = cp.Parameter(nonneg=True, name="r_max")
        if self.terminal_feasible_:
            cons.append(cp.norm(S[:, T] - self.psi_st_) <= self.r_max_)   # (13b) via Prop. 3
        self.robust_ = cp.Problem(cp.Minimize(cost), cons)
        assert self.robust_.is_dcp(dpp=True)
        self.U_, self.S_, self.Delta_ = U, S, Delta

    def _reset_extra(self, task) -> None:
        T = self.horizon
        self._prev = None
        self.coverage_hits_, self.coverage_steps_ = 0, 0
        self.x_ref_.value = np.tile(task.target[:, None], (1, T))
        psi_st, u_st, _ = self.model_.steady_input(task.target)
        self.psi_st_.value = psi_st
        r = prop3_radius(task.P, task.q, task.H, task.g, self.model_.C_, self.K_, task.target, u_st) \
            if self.terminal_feasible_ else 0.0
        self.r_max_value_ = r
        self.r_max_.value = max(r, 0.0)

    # ---------------------------------------------------------------- online
    def _selection_reference(self, psi) -> tuple[np.ndarray, np.ndarray, str, float]:
        """``(Psi (N, T), U (m, T), status, solver_time_s)``: ``(Psi_t, u_t)``, ``t = 0..T-1``, of the selection problem (19).

        When (19) is unsolved, a rollout of the remaining plan (padded with the
        input set's centre) stands in; ``status`` and the solver time are those
        of (19) either way (they count in the step's statistics).
        """
        sel = self.selection_
        x0 = self.lifting_.C @ psi
        assign(sel.psi0, psi)
        assign(sel.x_ref, np.tile(x0[:, None], (1, self.horizon)))
        status, t_solve = self._solve_problem(sel.problem)
        if self.solved(status):
            return sel.Psi.value[:, :-1], sel.U.value, status, t_solve
        T = self.horizon
        U = np.tile(self.u_default_[:, None], (1, T))
        if self.plan_ is not None:
            rest = self.plan_[:, self.plan_age_ + 1:]
            U[:, : rest.shape[1]] = rest
        traj = self.model_.rollout(psi, U.T)
        return traj[:-1].T, U, status, t_solve

    def _solve(self, psi):
        m = self.model_
        self._check_coverage(psi)
        ref_psi, ref_u, sel_status, t_sel = self._selection_reference(psi)
        idx = m.nearest_training_points(ref_psi.T, ref_u.T)
        assign(self.psi_tr_, m.psi_train_[idx].T)
        assign(self.u_tr_, m.u_train_[idx].T)
        assign(self.eps_sur_, m.errors_train_[idx].T)                   # (19): eps_t^sur = eps(Psi_t^tr, u_t^tr)
        assign(self.psi0_, psi)
        status, t_rob = self._solve_problem(self.robust_)
        t_total = t_sel + t_rob
        extra = {"selection_status": sel_status, "training_index": idx}
        if self.solved(status):
            extra["delta"] = self.Delta_.value.copy()
            planned = (m.C_ @ self.S_.value).T
            n_s = self.task_.P.shape[0]
            gamma = np.zeros((self.horizon + 1, n_s))
            if self.Gamma_ is not None:
                gamma[1:] = self.Gamma_.value.T
            U = self.U_.value.copy()
            self._prev = (np.concatenate([psi, U[:, 0]]), m.errors_train_[idx[0]],
                          np.concatenate([m.psi_train_[idx[0]], m.u_train_[idx[0]]]))
            return U, StepStats(t_total, status, float(self.robust_.value), planned_states=planned,
                                backoffs=gamma, extra=extra)
        self._prev = None
        return None, StepStats(t_total, status, extra=extra)

    def _check_coverage(self, psi) -> None:
        """Coverage of the one-step bound of (15a) at t = 1: ``||eps_x(z_0) - eps^sur_0|| <= L ||z_0 - z_0^tr||``."""
        prev = getattr(self, "_prev", None)
        if self.psi_ is None or prev is None:
            return
        m = self.model_
        err = psi[: m.C_.shape[0]] - m.A_data_ @ self.psi_ - m.B_data_ @ self.u_prev_
        ok, _, _ = one_step_covered(err, prev[1], prev[0], prev[2], self.L_eps_)
        self.coverage_hits_ += int(ok)
        self.coverage_steps_ += 1

    def run_info(self) -> dict:
        info = super().run_info()
        info.update({
            "L_eps": self.L_eps_,
            "L_eps_lower": self.L_lower_,
            "terminal_feasible": self.terminal_feasible_,
            "cond14_value": self.cond14_value_,
            "r_max": getattr(self, "r_max_value_", float("nan")),
            "coverage": (self.coverage_hits_ / self.coverage_steps_) if getattr(self, "coverage_steps_", 0) else float("nan"),
            "coverage_steps": int(getattr(self, "coverage_steps_", 0)),
        })
        return info
