"""Oracle NMPC: nonlinear MPC on the env's TRUE model (a privileged yardstick).

What perfect knowledge of the dynamics achieves with the same horizon, cost
and input set as the nominal Koopman MPC (problem (7), ``nominal-kmpc``), so
that every data-driven controller of the suite can be compared with it. It
learns nothing: the runner hands it the env's
:class:`~rkmpc_bench.true_model.TrueModel` through
:meth:`OracleNMPC.set_true_model` before ``fit`` (``privileged = True``; no
data-driven controller ever sees that model).

Problem solved at control step ``k`` (``k = 0`` right after ``reset``) from
the measured state ``x_0``, with ``S = model.substeps`` integration
substeps per control step and the stage parameters
``p_{k+t} = model.stage_parameters(k + t)`` (model parameters incl. a drift
schedule, deterministic input disturbance) of every planned step ``t``::

    min   sum_{t=1}^{T} (x_t - x_target)' Q (x_t - x_target) + sum_{t=0}^{T-1} u_t' R u_t     (4a)
    s.t.  z_{t,0} = x_t,  z_{t,j+1} = f_h(z_{t,j}, u_t, p_{k+t}) (j = 0..S-1),  x_{t+1} = z_{t,S}
          action_low <= u_t <= action_high,  H u_t <= g            t = 0..T-1              (6d)
          P x_t <= q                                               t = 1..T                (6e)

``f_h`` is one substep of the model (``model.substep_casadi``, RK4 of
``h = dt / S`` seconds for the planar envs) with the input held over the
control step (zero-order hold, as ``env.step``). The cost is exactly that of
the nominal MPC (7): the state error to the target on the planned steps
``1..T`` and the action itself (normalised action units, penalised towards
``u = 0``, not towards an equilibrium input) on steps ``0..T-1``. Units:
``x`` in the env's state units, ``u`` the normalised action, ``Q`` per
squared state unit, ``R`` per squared action unit, ``dt`` in seconds.

Transcription: direct multiple shooting with one shooting node per
*substep* (``T S`` nodes ``z`` of ``n`` states and ``T`` inputs; ``x_0`` is a
parameter, not a variable), built once per task as a CasADi SX NLP whose
parameters are ``x_0``, the target and the ``T`` stage-parameter vectors,
solved by IPOPT (exact Hessian, MUMPS). The state constraints (6e) are
imposed at the **control steps** only (the nodes ``z_{t,S} = x_{t+1}``),
like (7) and like the runner's violation metric; the state between samples
is not constrained. Single-input rows of ``H u <= g`` become variable bounds
(intersected with the action box); other rows stay linear constraints.

Warm start: the previous solution shifted by the number of control steps
elapsed, its appended last step simulated with the last input; the
multipliers too (``warm_start_duals``, on by default: IPOPT
``warm_start_init_point`` with :data:`WARM_START_OPTIONS`; the first step
of an episode is a cold start). Measured on the 12 Duffing scenarios of
``duffing_paper`` + ``duffing_stress`` (80 steps each): the dual warm start
takes the mean IPOPT iteration count from 5.7 to 3.5 and the mean IPOPT CPU
time per step by about 30 %.

Layers (``StepStats.fallback``; ``status`` is always the hard problem's):

=============  ================================================================
``""``         the hard problem above solved (``status = "optimal"``)
``"soft"``     the hard problem failed (infeasible, iteration limit, ...):
               (6e) becomes ``P x_t - q <= s_t``, ``s_t >= 0``, and
               ``slack_penalty * sum_{t,i} s_{t,i}`` (an exact L1 penalty) is
               added to (4a); ``extra["slack"]`` is ``sum s`` and
               ``extra["slacks"]`` the ``(T, n_s)`` slacks (state units)
``"shifted"``  the soft problem failed too: the next input of the last
               successful plan
``"default"``  that plan is used up: the Chebyshev centre of the input set
               (``H u <= g`` within the action box)
=============  ================================================================

Exactness of the penalty: a local solution of the hard problem whose
multipliers of (6e) are all below ``slack_penalty`` is a local solution of
the soft problem with ``s = 0`` (exact-penalty theorem, Nocedal & Wright,
Thm. 17.3); :meth:`OracleNMPC.run_info` reports the largest such multiplier
met (``max_state_multiplier``; at most 0.97 on the Duffing scenarios, against
``slack_penalty = 1e4``). When the hard problem is infeasible, the soft
problem gives up at most ``1 / slack_penalty`` of summed violation per unit
of tracking cost: it plans the least (L1) violation over the horizon.
"""
from __future__ import annotations

import numpy as np

from .base import SOLVED_STATUSES, Controller, StepStats
from .mpc import chebyshev_center, weight_matrix

__all__ = ["OracleNMPC", "IPOPT_STATUS", "WARM_START_OPTIONS", "accept_residual"]

#: IPOPT options of the solves warm-started with multipliers (see the module docstring for the measurement).
WARM_START_OPTIONS = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                      "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-4}

#: IPOPT return statuses under the suite's short names (any other: the IPOPT name in lower case).
IPOPT_STATUS = {
    "Solve_Succeeded": "optimal",
    "Solved_To_Acceptable_Level": "optimal_inaccurate",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "max_cpu_time",
    "Restoration_Failed": "restoration_failed",
    "Search_Direction_Becomes_Too_Small": "step_too_small",
    "Diverging_Iterates": "diverging",
    "Invalid_Number_Detected": "invalid_number",
    "Error_In_Step_Computation": "step_error",
}


def accept_residual(tol: float) -> float:
    """Largest constraint residual of an accepted solution, ``max(100 tol, 1e-7)`` (state units).

    Applied to the shooting gaps, (6e) and (6d) of every solution: an IPOPT
    ``Solved_To_Acceptable_Level`` point (whose constraint tolerance is
    IPOPT's loose ``acceptable_constr_viol_tol``) is kept only below it.
    """
    return max(100.0 * tol, 1e-7)


def _positive_int(value, field_name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{field_name}: expected a positive integer, got {value!r}")
    return int(value)


def _positive_float(value, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{field_name}: expected a positive finite number, got {value!r}")
    return float(value)


class _Layer:
    """One NLP (hard or soft), built once: its IPOPT solvers (cold; warm if used), bounds and slack count."""

    def __init__(self, cold, warm, lbx, ubx, lbg, ubg, n_slack: int):
        self.cold, self.warm = cold, warm
        self.lbx, self.ubx, self.lbg, self.ubg = lbx, ubx, lbg, ubg
        self.n_slack = n_slack


class OracleNMPC(Controller):
    """Nonlinear MPC on the env's true model (problem and layers: see the module docstring).

    Parameters
    ----------
    horizon : int
        Planning horizon ``T`` in control steps (as the data-driven MPCs; Duffing: 10).
    Q, R : float, sequence or matrix
        Weights of the cost (4a): scalar (times identity), diagonal or full;
        ``Q`` on the state error to the target (per squared state unit), ``R``
        on the normalised action (per squared action unit). Same defaults as
        :class:`~rkmpc_bench.controllers.mpc.KoopmanMPC`.
    slack_penalty : float
        Weight ``rho`` of the exact L1 penalty of the soft layer, per unit of
        summed constraint violation (state units). Same name and default as
        ``rkmpc``.
    max_iter : int
        IPOPT iteration limit per solve (hard and soft layer each).
    tol : float
        IPOPT's ``tol`` and ``constr_viol_tol``: a plan's shooting gaps and
        its violation of (6e) are at most about this (state units).
    warm_start_duals : bool
        Warm-start the multipliers as well as the primal variables (IPOPT
        ``warm_start_init_point``); the primal warm start is always on.
    max_cpu_time : float
        IPOPT's time limit per solve in seconds (``max_cpu_time``), so that no
        step can hang.
    ipopt_options : dict, optional
        Further IPOPT options (names without the ``ipopt.`` prefix), applied
        last; an unknown name fails when the NLPs are built (in ``fit``).

    Attributes
    ----------
    privileged : bool
        ``True``: the runner calls :meth:`set_true_model` before ``fit``.

    Notes
    -----
    Measured on Duffing (``n = 2``, 10 substeps, ``T = 10``: 200 node states
    and 10 inputs; 12 scenarios of ``duffing_paper`` and ``duffing_stress``,
    80 steps each, 2 cores shared with other jobs): when the hard problem
    solves, 3-4 IPOPT iterations, a median of 2.5-5 ms of IPOPT CPU time per
    step (``extra["solver_cpu_s"]``; IPOPT's wall time ``solver_time_s`` is
    higher under load), about 1.1-1.5 ms more wall time per step in Python
    and the CasADi call; a step where the hard problem is infeasible costs
    20-100 ms (IPOPT needs 20-70 iterations to declare infeasibility, then the
    soft solve). Building the four solvers takes 0.1-0.4 s.
    """

    name = "oracle-nmpc"
    privileged = True

    def __init__(self, *, horizon: int = 10, Q=1.0, R=0.01, slack_penalty: float = 1e4, max_iter: int = 200,
                 tol: float = 1e-8, warm_start_duals: bool = True, max_cpu_time: float = 10.0,
                 ipopt_options: dict | None = None):
        super().__init__()
        self.horizon = _positive_int(horizon, "horizon")
        for fname, val in (("Q", Q), ("R", R)):
            try:
                arr = np.asarray(val, dtype=float)
                ok = arr.ndim <= 2 and arr.size > 0 and bool(np.all(np.isfinite(arr)))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"{fname}: expected a finite scalar, diagonal or matrix, got {val!r}")
        self.Q, self.R = Q, R
        self.slack_penalty = _positive_float(slack_penalty, "slack_penalty")
        self.max_iter = _positive_int(max_iter, "max_iter")
        self.tol = _positive_float(tol, "tol")
        if not isinstance(warm_start_duals, bool):
            raise ValueError(f"warm_start_duals: expected true or false, got {warm_start_duals!r}")
        self.warm_start_duals = warm_start_duals
        self.max_cpu_time = _positive_float(max_cpu_time, "max_cpu_time")
        if ipopt_options is None:
            ipopt_options = {}
        if not isinstance(ipopt_options, dict) or not all(isinstance(k, str) for k in ipopt_options):
            raise ValueError(f"ipopt_options: expected a mapping of IPOPT option names to values, got {ipopt_options!r}")
        self.ipopt_options = dict(ipopt_options)
        self.model_ = None
        self.built_key_ = None

    # ------------------------------------------------------------ set-up
    def validate(self, task) -> None:
        """Check ``Q`` and ``R`` against the task's sizes (``ValueError`` naming the field)."""
        weight_matrix(self.Q, task.n, "Q")
        weight_matrix(self.R, task.m, "R")

    def set_true_model(self, model) -> None:
        """Give the controller the env's :class:`~rkmpc_bench.true_model.TrueModel` (before ``fit``)."""
        for attr in ("n", "m", "substeps", "substep_casadi", "stage_parameters", "action_low", "action_high"):
            if not hasattr(model, attr):
                raise ValueError(f"model: expected a TrueModel, got {type(model).__name__} without {attr!r}")
        self.model_ = model
        self.built_key_ = None

    def _require_model(self, where: str):
        if self.model_ is None:
            raise RuntimeError(f"{self.name}: {where} needs the true model; call set_true_model(model) first "
                               "(the runner does so for controllers with privileged = True)")
        return self.model_

    def fit(self, dataset) -> "OracleNMPC":
        """Build the NLPs for ``dataset.task`` (the recorded data are not used); return ``self``."""
        self._require_model("fit")
        self._build_for(dataset.task)
        return self

    def _key(self, task):
        return (id(self.model_),) + tuple(np.ascontiguousarray(a).tobytes() for a in (task.P, task.q, task.H, task.g))

    def _build_for(self, task) -> None:
        model = self.model_
        if (int(model.n), int(model.m)) != (task.n, task.m):
            raise ValueError(f"model: {model.n} states and {model.m} actions, but the task has {task.n} and {task.m}")
        self.validate(task)
        self.Q_ = weight_matrix(self.Q, task.n, "Q")
        self.R_ = weight_matrix(self.R, task.m, "R")
        a_lo = np.asarray(model.action_low, dtype=float).reshape(task.m)
        a_hi = np.asarray(model.action_high, dtype=float).reshape(task.m)
        lo, hi = a_lo.copy(), a_hi.copy()
        H, g = np.asarray(task.H, dtype=float), np.asarray(task.g, dtype=float)
        general = []
        for h_row, g_i in zip(H, g):
            nz = np.flatnonzero(h_row)
            if len(nz) == 1:        # a bound on one input
                j = nz[0]
                if h_row[j] > 0:
                    hi[j] = min(hi[j], g_i / h_row[j])
                else:
                    lo[j] = max(lo[j], g_i / h_row[j])
            elif len(nz) == 0:
                if g_i < 0:
                    raise ValueError("task.H: a zero row with g < 0 makes the input set empty")
            else:
                general.append((h_row, g_i))
        if np.any(lo > hi):
            raise ValueError(f"task.H: the input set is empty inside the action box (bounds {lo} > {hi})")
        self.u_lo_, self.u_hi_ = lo, hi
        self.H_gen_ = np.array([r for r, _ in general], dtype=float).reshape(-1, task.m)
        self.g_gen_ = np.array([v for _, v in general], dtype=float)
        box = np.vstack([np.eye(task.m), -np.eye(task.m)])
        centre = chebyshev_center(np.vstack([H, box]), np.concatenate([g, a_hi, -a_lo]))
        self.u_default_ = np.clip(centre, lo, hi)
        self.n_p_ = int(np.asarray(model.stage_parameters(0), dtype=float).size)
        self._build_nlps(task)
        self.built_key_ = self._key(task)

    def _build_nlps(self, task) -> None:
        import casadi as ca

        model, T, S = self.model_, self.horizon, int(self.model_.substeps)
        n, m, n_p = task.n, task.m, self.n_p_
        P, q = np.asarray(task.P, dtype=float), np.asarray(task.q, dtype=float)
        n_s, n_h = P.shape[0], self.H_gen_.shape[0]
        self.n_s_, self.n_h_, self.P_, self.q_ = n_s, n_h, P, q

        xs, us, ps = ca.SX.sym("x", n), ca.SX.sym("u", m), ca.SX.sym("p", n_p)
        sub = ca.Function("substep", [xs, us, ps], [model.substep_casadi(xs, us, ps)])
        z, nodes = xs, []
        for _ in range(S):
            z = sub(z, us, ps)
            nodes.append(z)
        # the S nodes of one control step (S, n): the warm start's appended step, the cold guess
        self.step_nodes_ = ca.Function("step_nodes", [xs, us, ps], [ca.horzcat(*nodes).T])

        x0, target = ca.SX.sym("x0", n), ca.SX.sym("target", n)
        stage = ca.SX.sym("stage", n_p, T)
        U = ca.SX.sym("U", m, T)
        Z = ca.SX.sym("Z", n, T * S)   # node z_{t,j+1} is column t S + j
        Qm, Rm, Pm, Hm = ca.DM(self.Q_), ca.DM(self.R_), ca.DM(P), ca.DM(self.H_gen_)
        dyn, state, inp, cost, prev = [], [], [], 0, x0
        for t in range(T):
            for j in range(S):
                dyn.append(Z[:, t * S + j] - sub(prev, U[:, t], stage[:, t]))
                prev = Z[:, t * S + j]
            e = prev - target
            cost = cost + ca.bilin(Qm, e, e) + ca.bilin(Rm, U[:, t], U[:, t])
            if n_s:
                state.append(ca.mtimes(Pm, prev))
            if n_h:
                inp.append(ca.mtimes(Hm, U[:, t]))
        # variables [vec(U); vec(Z)] = [u_0, .., u_{T-1}, z_{0,1}, .., z_{T-1,S}]; constraints [gaps; P x; H u]
        w = ca.vertcat(ca.vec(U), ca.vec(Z))
        pvec = ca.vertcat(x0, target, ca.vec(stage))
        g_dyn = ca.vertcat(*dyn)
        g_state = ca.vertcat(*state) if n_s else ca.SX(0, 1)
        g_inp = ca.vertcat(*inp) if n_h else ca.SX(0, 1)
        self.n_w_, self.n_dyn_ = m * T + n * T * S, n * T * S

        opts = {
            "print_time": False, "record_time": True, "error_on_fail": False,
            "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.tol": self.tol, "ipopt.constr_viol_tol": self.tol,
            "ipopt.max_iter": self.max_iter, "ipopt.max_cpu_time": self.max_cpu_time,
            # no relaxation of bounds and inequalities: a plan meets (6d), (6e) to round-off (with
            # IPOPT's default 1e-8 the closed loop ended up to 9e-9 outside a bound); same iteration counts
            "ipopt.bound_relax_factor": 0.0,
        }
        user = {f"ipopt.{k}": v for k, v in self.ipopt_options.items()}
        cold_opts = {**opts, **user}
        # IPOPT's options are fixed per solver: the dual warm start has its own
        warm_opts = {**opts, **{f"ipopt.{k}": v for k, v in WARM_START_OPTIONS.items()}, **user}
        lbx = np.concatenate([np.tile(self.u_lo_, T), np.full(n * T * S, -np.inf)])
        ubx = np.concatenate([np.tile(self.u_hi_, T), np.full(n * T * S, np.inf)])
        lbg = np.concatenate([np.zeros(n * T * S), np.full(n_s * T, -np.inf), np.full(n_h * T, -np.inf)])
        ubg = np.concatenate([np.zeros(n * T * S), np.tile(q, T), np.tile(self.g_gen_, T)])

        def solvers(name, nlp):
            cold = ca.nlpsol(name, "ipopt", nlp, cold_opts)
            warm = ca.nlpsol(name + "_warm", "ipopt", nlp, warm_opts) if self.warm_start_duals else None
            return cold, warm

        hard = {"x": w, "p": pvec, "f": cost, "g": ca.vertcat(g_dyn, g_state, g_inp)}
        self.hard_ = _Layer(*solvers("oracle_hard", hard), lbx, ubx, lbg, ubg, 0)
        s = ca.SX.sym("s", n_s * T)   # soft layer: P x_t - s_t <= q, s_t >= 0, cost + rho sum(s)
        soft = {"x": ca.vertcat(w, s), "p": pvec, "f": cost + self.slack_penalty * ca.sum1(s),
                "g": ca.vertcat(g_dyn, g_state - s if n_s else g_state, g_inp)}
        self.soft_ = _Layer(*solvers("oracle_soft", soft), np.concatenate([lbx, np.zeros(n_s * T)]),
                            np.concatenate([ubx, np.full(n_s * T, np.inf)]), lbg, ubg, n_s * T)

    # ------------------------------------------------------------ episode
    def reset(self, obs, task) -> None:
        """Start an episode: step counter ``k = 0``, target ``task.target``, no previous plan.

        Rebuilds the NLPs only if the task's constraints differ from those
        they were built for (the target is a parameter).
        """
        self._require_model("reset")
        if self.built_key_ != self._key(task):
            self._build_for(task)
        self.task_ = task
        self.target_ = np.asarray(task.target, dtype=float).copy()
        self.k_ = 0
        self.sol_ = None                  # last successful solution (dict, see _solve), with its step "k"
        self.plan_, self.plan_age_ = None, 0
        self.counts_ = {"steps": 0, "hard_steps": 0, "soft_steps": 0, "shifted_steps": 0, "default_steps": 0}
        self.max_multiplier_ = 0.0

    def _stage(self, k: int) -> np.ndarray:
        """Stage parameters of the planned steps ``k..k+T-1``, shape ``(n_p, T)``."""
        ps = [np.asarray(self.model_.stage_parameters(k + t), dtype=float).reshape(self.n_p_)
              for t in range(self.horizon)]
        return np.stack(ps, axis=1)

    def _simulate(self, x, U, stage, Z, t0: int) -> None:
        """Fill the nodes of steps ``t0..T-1`` of ``Z`` by simulating ``U`` from ``x`` (the guess)."""
        S = int(self.model_.substeps)
        for t in range(t0, self.horizon):
            Z[t * S:(t + 1) * S] = np.asarray(self.step_nodes_(x, U[t], stage[:, t]))
            x = Z[(t + 1) * S - 1]

    def _initial_guess(self, x0, stage):
        """Primal guess ``U (T, m)``, ``Z (T S, n)`` and multiplier guess (``None``: cold start)."""
        T, S, n, m = self.horizon, int(self.model_.substeps), self.task_.n, self.task_.m
        sol = self.sol_
        Z = np.empty((T * S, n))
        if sol is None or self.k_ - sol["k"] >= T:
            U = np.tile(self.u_default_, (T, 1))
            self._simulate(x0, U, stage, Z, 0)
            return U, Z, None
        d = self.k_ - sol["k"]               # control steps since that solution (1 unless a fallback acted)
        U = np.vstack([sol["U"][d:], np.repeat(sol["U"][-1:], d, axis=0)])
        Z[:(T - d) * S] = sol["Z"][d * S:]
        self._simulate(Z[(T - d) * S - 1], U, stage, Z, T - d)

        def shift(a):  # per-step blocks shifted by d steps, the last block repeated
            if not a.size:
                return a
            a = a.reshape(T, -1)
            return np.vstack([a[d:], np.repeat(a[-1:], d, axis=0)]).ravel()

        duals = tuple(shift(a) for a in sol["lam"])
        return U, Z, duals

    def _solve(self, layer: _Layer, x0, stage, U, Z, duals):
        """Solve one layer from the guess; return ``(status, ipopt_time_s, solution dict or None)``.

        Never raises: a solver exception becomes status ``"solver_error: <type>"``.
        A solution is returned only for a solved status (``optimal``,
        ``optimal_inaccurate``) whose largest constraint residual is at most
        :func:`accept_residual` ``(tol)``; otherwise ``"inaccurate_rejected"``.
        The time is IPOPT's own (``t_wall_total`` of the solver statistics).
        """
        T, S, n, m, n_s = self.horizon, int(self.model_.substeps), self.task_.n, self.task_.m, self.n_s_
        w0 = np.concatenate([U.ravel(), Z.ravel()])
        if layer.n_slack:
            X = Z[S - 1::S]
            w0 = np.concatenate([w0, np.maximum(X @ self.P_.T - self.q_, 0.0).ravel()])
        args = dict(x0=w0, p=np.concatenate([x0, self.target_, stage.T.ravel()]),
                    lbx=layer.lbx, ubx=layer.ubx, lbg=layer.lbg, ubg=layer.ubg)
        solver = layer.cold
        if duals is not None and layer.warm is not None:
            lam_dyn, lam_state, lam_inp, lam_u = duals
            args["lam_g0"] = np.concatenate([lam_dyn, lam_state, lam_inp])
            args["lam_x0"] = np.concatenate([lam_u, np.zeros(n * T * S + layer.n_slack)])
            solver = layer.warm
        try:
            res = solver(**args)
            st = solver.stats()
        except Exception as exc:  # noqa: BLE001  (a failing solve never raises)
            return f"solver_error: {type(exc).__name__}", 0.0, None
        ret = str(st.get("return_status", "unknown"))
        status = IPOPT_STATUS.get(ret, ret.lower())
        t = float(st.get("t_wall_total", np.nan))
        self._iters += int(st.get("iter_count", 0))
        self._cpu += float(st.get("t_proc_total", np.nan))
        x = np.asarray(res["x"], dtype=float).ravel()
        gv = np.asarray(res["g"], dtype=float).ravel()
        if status not in SOLVED_STATUSES or not np.all(np.isfinite(x)):
            return status, t, None
        resid = max(float(np.max(gv - layer.ubg, initial=0.0)), float(np.max(layer.lbg - gv, initial=0.0)))
        if not resid <= accept_residual(self.tol):
            return "inaccurate_rejected", t, None
        lam_g = np.asarray(res["lam_g"], dtype=float).ravel()
        lam_x = np.asarray(res["lam_x"], dtype=float).ravel()
        nd, nsT = self.n_dyn_, n_s * T
        sol = {"U": x[:m * T].reshape(T, m), "Z": x[m * T:self.n_w_].reshape(T * S, n),
               "slack": x[self.n_w_:], "objective": float(res["f"]), "residual": resid,
               "lam": (lam_g[:nd], lam_g[nd:nd + nsT], lam_g[nd + nsT:], lam_x[:m * T])}
        return status, t, sol

    def act(self, obs) -> np.ndarray:
        """Plan from ``obs`` with the stage parameters of steps ``k..k+T-1``; return ``u_0`` (action units).

        Sets :attr:`last_stats`: ``solver_time_s`` (IPOPT's own time, hard +
        soft solve), ``status`` (the hard problem's), ``objective`` (of the
        layer that answered, incl. the penalty for ``soft``), ``fallback``,
        ``planned_states`` ``(T + 1, n)`` (``x_0`` and the shooting nodes at
        the control steps), ``planned_inputs`` ``(T, m)``, ``backoffs`` zeros
        ``(T + 1, n_s)`` (no tube is claimed) and ``extra``: ``slack``,
        ``slack_max``, ``slacks`` (soft layer), ``iterations`` (IPOPT, all
        solves), ``solver_cpu_s``, ``hard_status``/``soft_status`` (when
        the hard problem failed). Never raises for a failing solve.
        """
        self._require_model("act")
        if getattr(self, "task_", None) is None or not hasattr(self, "k_"):
            raise RuntimeError(f"{self.name}: call reset(obs, task) before act")
        T, S = self.horizon, int(self.model_.substeps)
        x0 = np.asarray(obs, dtype=float).reshape(self.task_.n)
        self._iters, self._cpu = 0, 0.0
        extra = {"slack": 0.0, "slack_max": 0.0, "slacks": None}
        t_total, fallback, sol = 0.0, "", None
        if np.all(np.isfinite(x0)):
            stage = self._stage(self.k_)
            U0, Z0, duals = self._initial_guess(x0, stage)
            status, t_total, sol = self._solve(self.hard_, x0, stage, U0, Z0, duals)
            if sol is not None:
                self.counts_["hard_steps"] += 1
                if self.n_s_:
                    self.max_multiplier_ = max(self.max_multiplier_, float(np.max(np.abs(sol["lam"][1]))))
            else:
                extra["hard_status"] = status
                soft_status, t_soft, sol = self._solve(self.soft_, x0, stage, U0, Z0, duals)
                t_total += t_soft
                extra["soft_status"] = soft_status
                if sol is not None:
                    fallback = "soft"
                    slacks = np.maximum(sol["slack"].reshape(T, self.n_s_), 0.0)
                    extra.update(slack=float(slacks.sum()), slack_max=float(slacks.max(initial=0.0)), slacks=slacks)
                    self.counts_["soft_steps"] += 1
        else:
            status = "nonfinite_state"
            extra["hard_status"] = extra["soft_status"] = status
        extra["iterations"], extra["solver_cpu_s"] = self._iters, self._cpu
        self.counts_["steps"] += 1
        if sol is not None:
            sol["k"] = self.k_
            self.sol_ = sol
            U = np.clip(sol["U"], self.u_lo_, self.u_hi_)   # IPOPT may end 1e-8 outside a bound
            self.plan_, self.plan_age_ = U, 0
            planned = np.vstack([x0, sol["Z"][S - 1::S]])
            stats = StepStats(t_total, status, sol["objective"], fallback, planned_states=planned,
                              backoffs=np.zeros((T + 1, self.n_s_)), planned_inputs=U.copy(), extra=extra)
            u = U[0]
        elif self.plan_ is not None and self.plan_age_ + 1 < self.plan_.shape[0]:
            self.plan_age_ += 1
            u, fallback = self.plan_[self.plan_age_], "shifted"
            self.counts_["shifted_steps"] += 1
            stats = StepStats(t_total, status, float("nan"), fallback, extra=extra)
        else:
            self.plan_ = None
            u, fallback = self.u_default_, "default"
            self.counts_["default_steps"] += 1
            stats = StepStats(t_total, status, float("nan"), fallback, extra=extra)
        self.last_stats = stats
        self.k_ += 1
        return np.asarray(u, dtype=float).copy()

    def run_info(self) -> dict:
        """Diagnostics for ``episodes.csv``.

        ``privileged`` (True), ``model_exact`` (the model's own claim), the
        horizon, the episode's step counts per layer (``hard_steps``,
        ``soft_steps``, ``shifted_steps``, ``default_steps``) and
        ``max_state_multiplier``, the largest multiplier of (6e) in a hard
        solution (the exact penalty needs ``slack_penalty`` above it).
        """
        info = {"privileged": True, "horizon": self.horizon}
        if self.model_ is not None:
            info["model_exact"] = bool(getattr(self.model_, "exact", True)) and not getattr(self.model_, "unmodelled", ())
        counts = getattr(self, "counts_", None)
        if counts is not None:
            info.update(counts)
            info["max_state_multiplier"] = self.max_multiplier_
        return info
