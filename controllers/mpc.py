"""Machinery shared by the Koopman MPC controllers.

* :func:`weight_matrix` and :func:`matrix_sqrt` turn config weights into cost factors;
* :func:`chebyshev_center` gives the safe default input of the input polytope;
* :func:`build_tracking_problem` builds problem (7) of the paper once, as a
  DPP-compliant CVXPY problem whose per-step data are ``Parameter`` s;
* :func:`solve_problem` solves any CVXPY problem (through CVXPY's public
  ``Problem.solve``) without ever raising;
* :func:`assign` sets a ``Parameter`` value cheaply;
* :class:`KoopmanMPC` is the base class: it fits the Hankel Koopman model,
  tracks the lifted state online with the same history rule as in training
  (ERRATA 2), and applies the documented fallback when a solve fails.

Formulations (``formulation``): ``"numeric"`` (default) emits the step's
condensed problem data from numpy (:class:`~controllers.solvers.QPData`) and
hands them to a solver of :mod:`controllers.solvers` through the solver's
own API; ``"cvxpy"`` solves the CVXPY problem built once with ``Parameter`` s
(the modelling reference, any installed CVXPY solver). Both solve the same
problem (tests compare the plans on recorded states).

Fallback (used by every subclass unless it overrides :meth:`KoopmanMPC._fallback`):
when the step's problem has no solution, apply the next input of the last
successful plan (``fallback="shifted"``); once that plan is used up, apply the
Chebyshev centre of the input set ``H u <= g`` (``fallback="default"``; for a
symmetric box that is ``u = 0``).
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.optimize import linprog

from rkmpc_bench.koopman import KoopmanModel, heldout_prediction_errors, select_ridge

from .base import SOLVED_STATUSES, Controller, StepStats
from .solvers import SOLVERS, SolverSettings, make_solver

__all__ = [
    "weight_matrix",
    "matrix_sqrt",
    "chebyshev_center",
    "TrackingProblem",
    "build_tracking_problem",
    "solve_problem",
    "cvxpy_solve_args",
    "canonicalise",
    "max_constraint_residual",
    "assign",
    "condensed_tracking",
    "KoopmanMPC",
    "FORMULATIONS",
]

#: How a controller's problems are solved (module docstring).
FORMULATIONS = ("numeric", "cvxpy")


def weight_matrix(value, size: int, field_name: str) -> np.ndarray:
    """A symmetric positive semidefinite ``size x size`` weight from a scalar, a diagonal or a matrix."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field_name}: expected a number, {size} diagonal entries or a {size}x{size} matrix, "
                         f"got {value!r}") from None
    if arr.ndim == 0:
        W = float(arr) * np.eye(size)
    elif arr.ndim == 1 and arr.shape[0] == size:
        W = np.diag(arr)
    elif arr.shape == (size, size):
        W = 0.5 * (arr + arr.T)
    else:
        raise ValueError(f"{field_name}: expected a scalar, {size} diagonal entries or a {size}x{size} matrix, got {value!r}")
    if not np.all(np.isfinite(W)):
        raise ValueError(f"{field_name}: entries must be finite, got {value!r}")
    if np.linalg.eigvalsh(W).min() < -1e-12:
        raise ValueError(f"{field_name}: must be positive semidefinite, got {value!r}")
    return W


def matrix_sqrt(W: np.ndarray) -> np.ndarray:
    """Symmetric square root ``W^(1/2)`` of a PSD matrix, so ``x' W x = ||W^(1/2) x||^2``."""
    w, V = np.linalg.eigh(W)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def chebyshev_center(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Centre of the largest ball inside ``{u : H u <= g}`` (Boyd and Vandenberghe, Sec. 8.5.1)."""
    H = np.asarray(H, dtype=float)
    m = H.shape[1]
    norms = np.linalg.norm(H, axis=1)
    c = np.zeros(m + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([H, norms[:, None]]), b_ub=g,
                  bounds=[(None, None)] * m + [(0, None)], method="highs")
    if res.status != 0:
        raise ValueError(f"input set: H u <= g is empty or unbounded (linprog status {res.status})")
    return res.x[:m]


@dataclass
class TrackingProblem:
    """Problem (7), built once. Per-step data: ``psi0`` (N,), ``x_ref`` (n, T)."""

    problem: cp.Problem
    psi0: cp.Parameter
    x_ref: cp.Parameter
    U: cp.Variable
    Psi: cp.Variable


def build_tracking_problem(A, B, C, P, q, H, g, Q_half, R_half, T: int) -> TrackingProblem:
    """Nominal Koopman MPC, problem (7) of the paper, as a DPP problem.

    minimise   sum_{t=1}^T ||Q^(1/2) (C Psi_t - x_ref_t)||^2 + sum_{t=0}^{T-1} ||R^(1/2) u_t||^2   (4a)
    subject to Psi_0 = psi0,  Psi_{t+1} = A Psi_t + B u_t                                       (7b)
               H u_t <= g  for t in [0, T-1]                                                    (6d)
               P C Psi_t <= q  for t in [1, T]                                                  (6e)

    Used with ``x_ref`` = the target by ``nominal-kmpc`` and with ``x_ref`` = the
    current state by the surrogate selection (19) of ``rkmpc-paper``.
    """
    N, m = B.shape
    n = C.shape[0]
    psi0 = cp.Parameter(N, name="psi0")
    x_ref = cp.Parameter((n, T), name="x_ref")
    U = cp.Variable((m, T), name="u")
    Psi = cp.Variable((N, T + 1), name="psi")
    X = C @ Psi[:, 1:]
    cost = cp.sum_squares(Q_half @ (X - x_ref)) + cp.sum_squares(R_half @ U)
    cons = [
        Psi[:, 0] == psi0,
        Psi[:, 1:] == A @ Psi[:, :-1] + B @ U,
        H @ U <= np.tile(g[:, None], (1, T)),
    ]
    if P.shape[0]:
        cons.append(P @ X <= np.tile(q[:, None], (1, T)))
    problem = cp.Problem(cp.Minimize(cost), cons)
    assert problem.is_dcp(dpp=True)
    return TrackingProblem(problem, psi0, x_ref, U, Psi)


#: An ``optimal_inaccurate`` solution is kept only if no constraint is violated by more than this.
INACCURATE_TOL = 1e-5


def solve_problem(problem: cp.Problem, solver: str, options: dict) -> tuple[str, float]:
    """Solve through CVXPY's ``Problem.solve`` without raising; returns ``(status, solver_time_s)``.

    A solver exception is reported as status ``"solver_error"``. An
    ``optimal_inaccurate`` answer is re-checked: if any constraint residual
    exceeds :data:`INACCURATE_TOL` (scaled by the largest constant of the
    constraint) the status becomes ``"inaccurate_rejected"`` and the step is
    treated as unsolved (with the back-offs of ``rkmpc-paper`` reaching 1e20,
    ECOS returns such points, with negative back-offs). The solver time is the
    solver's own figure (``solver_stats.solve_time``; for ECOS plus its
    ``setup_time``, the KKT setup ECOS redoes at every call, so the figure is
    the whole call as on the numeric layer, :mod:`controllers.solvers`), NaN
    when the solver does not report one.
    """
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": the status says so and is recorded per step
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", RuntimeWarning)  # overflow while evaluating a diverged plan
            problem.solve(solver=solver, **options)
        status = str(problem.status)
        if status == "optimal_inaccurate" and max_constraint_residual(problem) > INACCURATE_TOL:
            status = "inaccurate_rejected"
    except (cp.SolverError, ArithmeticError, ValueError):  # numerical failure inside the solver
        return "solver_error", float("nan")  # solver_stats would still hold the previous solve's time
    stats = problem.solver_stats
    t = getattr(stats, "solve_time", None) if stats is not None else None
    if t is not None and str(solver).upper() == "ECOS" and getattr(stats, "setup_time", None) is not None:
        t += stats.setup_time
    return status, float(t) if t is not None else float("nan")


def cvxpy_solve_args(settings: SolverSettings) -> tuple[str, dict]:
    """``(solver, options)`` for ``problem.solve`` from one solver's settings (``formulation: cvxpy``).

    OSQP gets ``warm_start`` from the settings (CVXPY's own OSQP warm start,
    on by default as in CVXPY) unless the options set it; ``reuse`` belongs
    to the numeric layer's Clarabel and means nothing to CVXPY.
    """
    options = dict(settings.options)
    if settings.name == "OSQP":
        options.setdefault("warm_start", settings.warm_start)
    return settings.name, options


def canonicalise(problem: cp.Problem, solver: str) -> None:
    """Let CVXPY canonicalise a DPP problem for ``solver`` now (public ``get_problem_data``, which caches the chain).

    Parameters without a value get a placeholder meanwhile (ones for ``pos``,
    the identity for matrix attributes, zeros otherwise) and are unset again.
    A problem CVXPY cannot canonicalise is left to its first solve.
    """
    unset = [p for p in problem.parameters() if p.value is None]
    try:
        for p in unset:
            attrs = p.attributes
            if attrs.get("pos"):
                p.value = np.ones(p.shape)
            elif attrs.get("neg"):
                p.value = -np.ones(p.shape)
            elif attrs.get("PSD") or attrs.get("symmetric") or attrs.get("diag"):
                p.value = np.eye(p.shape[0])
            else:
                p.value = np.zeros(p.shape)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem.get_problem_data(solver, enforce_dpp=True)
    except (cp.SolverError, ValueError, ArithmeticError):
        pass
    finally:
        for p in unset:
            p.value = None


_CHEAP_ATTRIBUTES = ("nonneg", "nonpos")


def assign(param: cp.Parameter, value) -> None:
    """``param.value = value`` with the checks that matter, about 10x cheaper.

    CVXPY's setter converts the value, projects it onto the parameter's
    domain and compares with ``allclose`` (60-80 us for any parameter). Here:
    a float copy, the shape check, the sign check for ``nonneg`` / ``nonpos``,
    then the leaf's public ``save_value``; a parameter with any other
    attribute (``pos``, ``PSD``, bounds, ...) goes through the CVXPY setter.
    Raises ``ValueError`` as the setter does.
    """
    arr = np.array(value, dtype=float)
    if arr.shape != param.shape:
        raise ValueError(f"Invalid dimensions {arr.shape} for Parameter value.")
    attrs = param.attributes
    for key, flag in attrs.items():
        if flag and key not in _CHEAP_ATTRIBUTES and key != "name":
            param.value = value
            return
    if attrs.get("nonneg") and arr.size and arr.min() < 0:
        raise ValueError("Parameter value must be nonnegative.")
    if attrs.get("nonpos") and arr.size and arr.max() > 0:
        raise ValueError("Parameter value must be nonpositive.")
    param.save_value(arr)


def condensed_tracking(pred, C, Q, R, T: int):
    """The input part of the condensed tracking cost (4a): ``(Bx, Hc)`` with ``Hc = Bx' Qbar Bx + Rbar``.

    With ``vec(Psi_0..Psi_T) = free + pred vec(U)`` (:func:`rkmpc_bench.koopman.prediction_matrix`),
    the outputs ``vec(C Psi_1..C Psi_T) = (I_T kron C)(free[N:] + pred[N:] vec(U))``; ``Bx = (I_T kron C)
    pred[N:]`` and the cost ``sum_t ||Q^(1/2)(C Psi_t - x_ref,t)||^2 + ||R^(1/2)(u_t - u_ref,t)||^2`` is
    ``u' Hc u + f' u + c0`` with ``f = 2 (Bx' Qbar r - Rbar vec(u_ref))``, ``r = (I_T kron C) free[N:] - vec(x_ref)``,
    ``c0 = r' Qbar r + vec(u_ref)' Rbar vec(u_ref)``, ``Qbar = I_T kron Q``, ``Rbar = I_T kron R``.
    """
    C = np.asarray(C, dtype=float)
    n, N = C.shape
    Bx_t = np.einsum("ij,tjk->tik", C, pred[N:].reshape(T, N, -1))     # (T, n, mT): block t is C pred[t+1]
    Bx = Bx_t.reshape(n * T, -1)
    QBx = np.matmul(Q, Bx_t).reshape(n * T, -1)
    Hc = Bx.T @ QBx + np.kron(np.eye(T), R)
    return Bx, 0.5 * (Hc + Hc.T)


def max_constraint_residual(problem: cp.Problem) -> float:
    """Largest constraint residual, each relative to ``1 + max |side|`` of its constraint."""
    worst = 0.0
    for c in problem.constraints:
        v = c.violation()
        if v is None:
            return float("inf")
        v = float(np.max(np.abs(np.atleast_1d(v)))) if np.size(v) else 0.0
        scale = 0.0
        for arg in c.args:
            val = arg.value
            if val is not None and np.size(val):
                scale = max(scale, float(np.max(np.abs(val))))
        worst = max(worst, v / (1.0 + scale))
    return worst


class KoopmanMPC(Controller):
    """Base class of the Koopman MPC controllers (see the module docstring).

    Parameters
    ----------
    d_x, d_u : int
        Delays of the Hankel lifting (paper: ``n_d = 3`` for Duffing).
    ridge : float or "auto"
        Ridge term of the least-squares fit (0: the paper's plain least squares;
        ``"auto"``: :func:`rkmpc_bench.koopman.select_ridge`, the smallest ridge
        whose model has ``||A||_op <= 1.5`` and spectral radius ``<= 1.1``).
    history : {"repeat", "zeros"}
        History before ``t = 0`` (ERRATA 2), the same in training and control.
    horizon : int
        Planning horizon ``T`` (paper: 10 for Duffing).
    Q, R : float, sequence or matrix
        Weights of the quadratic cost ``J`` of (4a): scalar (times identity), diagonal or full.
    solver : str, mapping or :class:`~controllers.solvers.SolverSettings`
        The solver and its settings, in one object (default ECOS, as in the
        paper): a name, or ``{name: ..., options: {...}, warm_start: ...,
        reuse: ...}`` (:meth:`SolverSettings.parse
        <controllers.solvers.SolverSettings.parse>`; without ``name``, the
        default solver). With ``formulation: numeric`` one of
        :data:`controllers.solvers.SOLVERS` (DAQP, OSQP, CLARABEL, ECOS); with
        ``formulation: cvxpy`` any installed CVXPY solver, its ``options``
        passed to ``problem.solve``. Kept as the attribute ``solver``.
    formulation : {"numeric", "cvxpy"}
        ``"numeric"`` (default): the condensed problem data from numpy, solved
        through the solver's own API; ``"cvxpy"``: the CVXPY problem built once
        with ``Parameter`` s, solved by ``problem.solve`` (module docstring).
    relative : list of str or int
        States (names from the task, or indices) whose delayed copies enter the
        lifting relative to their current value (translation-invariant lifting,
        :class:`rkmpc_bench.koopman.HankelLifting`); empty: the paper's lifting.
    """

    name = "koopman-mpc"

    #: The formulations this controller has (the first is the default).
    formulations: tuple = FORMULATIONS

    def __init__(self, *, d_x: int = 3, d_u: int = 3, ridge: float = 0.0, history: str = "repeat",
                 horizon: int = 10, Q=1.0, R=0.01, solver="ECOS", relative: list | tuple = (),
                 formulation: str | None = None):
        super().__init__()
        formulation = type(self).formulations[0] if formulation is None else formulation
        if formulation not in type(self).formulations:
            raise ValueError(f"formulation: expected one of {list(type(self).formulations)}, got {formulation!r}")
        self.formulation = formulation
        for fname, val in (("d_x", d_x), ("d_u", d_u)):
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < 0:
                raise ValueError(f"{fname}: expected a nonnegative integer, got {val!r}")
        if not isinstance(horizon, (int, np.integer)) or isinstance(horizon, bool) or horizon < 1:
            raise ValueError(f"horizon: expected a positive integer, got {horizon!r}")
        if not (ridge == "auto" or (isinstance(ridge, (int, float)) and not isinstance(ridge, bool)
                                    and np.isfinite(ridge) and ridge >= 0)):
            raise ValueError(f"ridge: expected a nonnegative number or 'auto', got {ridge!r}")
        if history not in ("repeat", "zeros"):
            raise ValueError(f"history: expected 'repeat' or 'zeros', got {history!r}")
        self.solver = self._checked_solver(solver, "solver", "ECOS")
        self.d_x, self.d_u, self.history = int(d_x), int(d_u), history
        self.ridge = ridge if ridge == "auto" else float(ridge)
        self.horizon, self.Q, self.R = int(horizon), Q, R
        if isinstance(relative, str) or not all(isinstance(r, (str, int, np.integer)) for r in relative):
            raise ValueError(f"relative: expected a list of state names or indices, got {relative!r}")
        self.relative = tuple(relative)

    def _checked_solver(self, value, where: str, default: str) -> SolverSettings:
        """``value`` as :class:`~controllers.solvers.SolverSettings`, for a solver this formulation can use.

        A name not installed in CVXPY, or without a numeric path with
        ``formulation: numeric``, raises ``ValueError`` naming ``where``.
        """
        settings = SolverSettings.parse(value, where, default)
        if settings.name not in cp.installed_solvers():
            raise ValueError(f"{where}: {settings.name!r} is not installed; installed: {cp.installed_solvers()}")
        if self.numeric and settings.name not in SOLVERS:
            raise ValueError(f"{where}: {settings.name!r} has no numeric path (formulation: {self.formulation}); "
                             f"expected one of {list(SOLVERS)}, or formulation: cvxpy for any CVXPY solver")
        return settings

    # ------------------------------------------------------------------ fit
    def validate(self, task) -> None:
        weight_matrix(self.Q, task.n, "Q")
        weight_matrix(self.R, task.m, "R")
        self._relative_indices(task)

    def _relative_indices(self, task) -> tuple[int, ...]:
        out = []
        for r in self.relative:
            if isinstance(r, str):
                if r not in task.state_names:
                    raise ValueError(f"relative: unknown state {r!r}; the task's states are {list(task.state_names)}")
                out.append(task.state_names.index(r))
            else:
                if not 0 <= int(r) < task.n:
                    raise ValueError(f"relative: state index {r!r} out of range for {task.n} states")
                out.append(int(r))
        return tuple(out)

    def fit(self, dataset) -> "KoopmanMPC":
        task = dataset.task
        self.Q_ = weight_matrix(self.Q, task.n, "Q")
        self.R_ = weight_matrix(self.R, task.m, "R")
        self.relative_ = self._relative_indices(task)
        if self.ridge == "auto":
            self.ridge_, _ = select_ridge(dataset, self.d_x, self.d_u, self.history, relative=self.relative_)
        else:
            self.ridge_ = self.ridge
        self.model_ = KoopmanModel(d_x=self.d_x, d_u=self.d_u, ridge=self.ridge_, history=self.history,
                                   relative=self.relative_).fit(dataset)
        self.lifting_ = self.model_.lifting_
        self.heldout_ = heldout_prediction_errors(dataset, self.lifting_, self.ridge_, self.horizon)
        self._fit_extra(dataset)
        self._build_for(task)
        return self

    def _fit_extra(self, dataset) -> None:
        """Hook for subclasses: offline work after the model fit (bounds, terminal sets)."""

    def _constraints_key(self, task):
        return tuple(np.ascontiguousarray(a).tobytes() for a in (task.P, task.q, task.H, task.g))

    def _build_for(self, task) -> None:
        self.built_key_ = self._constraints_key(task)
        self.u_default_ = chebyshev_center(task.H, task.g)
        self._numeric_solvers = {}
        self._build(task)
        if not self.numeric:
            for problem in self._problems():
                canonicalise(problem, self.solver_for(problem).name)   # now, not in the first step


    @property
    def numeric(self) -> bool:
        """Whether the problems are solved on the numeric layer (``formulation`` other than the CVXPY ones)."""
        return self.formulation == "numeric"

    def _problems(self) -> list:
        """The problems this controller solves: its public attributes that are problems."""
        out = []
        for name, val in vars(self).items():
            if name.startswith("_"):
                continue
            if isinstance(val, cp.Problem):
                out.append(val)
            elif isinstance(val, TrackingProblem):
                out.append(val.problem)
        return out

    def solver_for(self, problem: cp.Problem) -> SolverSettings:
        """The settings of the solver that solves ``problem`` (subclasses may pick per problem)."""
        return self.solver

    #: Called after every solve when set (``rkmpc-bench bench`` records the solves through it):
    #: ``on_solve(problem, settings, result, wall_s)``. On the numeric layer ``problem`` is the problem
    #: key (:meth:`reference_problem` gives its CVXPY form), ``settings`` the
    #: :class:`~controllers.solvers.SolverSettings` and ``result`` the
    #: :class:`~controllers.solvers.SolveResult`; on the CVXPY path ``problem`` is the ``cp.Problem``,
    #: ``settings`` is ``None`` and ``result`` the ``(status, solver_time_s)`` of :func:`solve_problem`.
    #: ``wall_s`` is the wall time of the solve call. The hook's own time counts in the step's latency.
    on_solve = None

    def _solve_problem(self, problem: cp.Problem) -> tuple[str, float]:
        """:func:`solve_problem` with this controller's solver and options for ``problem``."""
        solver, options = cvxpy_solve_args(self.solver_for(problem))
        if self.on_solve is None:
            return solve_problem(problem, solver, options)
        t0 = time.perf_counter()
        out = solve_problem(problem, solver, options)
        self.on_solve(problem, None, out, time.perf_counter() - t0)
        return out

    def reference_problem(self, key: str) -> cp.Problem:
        """The CVXPY problem (built once with ``Parameter`` s) that numeric problem ``key`` is the condensed form of.

        Its parameters hold the data of the last step, so solving it reproduces
        that step's solve on the modelling reference (tests, ``rkmpc-bench bench``).
        """
        raise KeyError(key)

    def _solve_numeric(self, key: str, data, settings: SolverSettings):
        """Solve numeric problem data (:mod:`controllers.solvers`) with the solver kept for ``key``.

        One solver object per problem ``key`` (a layer) and settings, made on
        first use: OSQP's in-place updates and warm starts, and a reused
        Clarabel solver, then follow that problem from step to step.
        Returns a :class:`~controllers.solvers.SolveResult`.
        """
        solver = self._numeric_solvers.get(key)
        if solver is None or solver.settings != settings:
            solver = self._numeric_solvers[key] = make_solver(settings)
        if self.on_solve is None:
            return solver.solve(data)
        t0 = time.perf_counter()
        out = solver.solve(data)
        self.on_solve(key, settings, out, time.perf_counter() - t0)
        return out

    def _build(self, task) -> None:
        """Build the step's optimisation problem(s) once (subclasses)."""
        raise NotImplementedError

    # ------------------------------------------------------------ episode
    def reset(self, obs, task) -> None:
        if not hasattr(self, "model_"):
            raise RuntimeError(f"{self.name}: call fit(dataset) before reset")
        if self._constraints_key(task) != self.built_key_:
            self._build_for(task)  # constraints changed: the only reason to rebuild
        self.task_ = task
        self.psi_ = None
        self.u_prev_ = None
        self.plan_ = None
        self.plan_age_ = 0
        self._observed = None   # (observation, lifted state) of the last observe, for the act that follows
        self._reset_extra(task)

    def _reset_extra(self, task) -> None:
        """Hook for subclasses: set the per-episode parameters (target)."""

    def lifted_state(self, obs) -> np.ndarray:
        """Current lifted state ``Psi_t`` from the measured state and the applied history."""
        x = np.asarray(obs, dtype=float)
        if self.psi_ is None:
            return self.lifting_.initial(x)
        return self.lifting_.update(self.psi_, self.u_prev_, x)

    def observe(self, obs) -> None:
        """Learn from the transition ``(x_{t-1}, u_{t-1}) -> x_t`` that ended at ``obs`` (the update).

        Lifts ``obs`` once (the lifted state is kept for the ``act(obs)``
        that follows) and runs the controller's online learning
        (:meth:`_observe`). Before the episode's first ``act`` there is no
        transition and nothing is learnt.
        """
        if getattr(self, "psi_", None) is None:
            return
        x = np.array(obs, dtype=float)
        psi = self.lifted_state(x)
        self._observe(psi)
        self._observed = (x, psi)

    def act(self, obs) -> np.ndarray:
        x = np.asarray(obs, dtype=float)
        seen, self._observed = getattr(self, "_observed", None), None
        t_update = 0.0
        if seen is not None:
            if not np.array_equal(seen[0], x):
                raise RuntimeError(f"{self.name}: act({x.tolist()}) after observe({seen[0].tolist()}): the update "
                                   "already learnt a transition into the observed state; act on that observation")
            psi = seen[1]             # observe(obs) has learnt from the transition and lifted the state
        else:
            psi = self.lifted_state(x)
            if self.psi_ is not None:  # not observed: learn from the last transition first, timed apart
                t0 = time.perf_counter()
                self._observe(psi)
                t_update = time.perf_counter() - t0
        plan, stats = self._solve(psi)
        stats.update_time_s = t_update
        if plan is not None:
            self.plan_, self.plan_age_ = plan, 0
            u = plan[:, 0]
            if stats.planned_inputs is None:
                stats.planned_inputs = np.array(plan, dtype=float).T  # (T, m): for the tube check on the true system
        else:
            u, stats.fallback = self._fallback(psi, stats)
        u = np.asarray(u, dtype=float).copy()
        self.psi_, self.u_prev_ = psi, u
        self.last_stats = stats
        return u

    def _observe(self, psi) -> None:
        """Learn from the transition that ended at ``psi`` (online controllers; nothing here)."""

    def _solve(self, psi) -> tuple[np.ndarray | None, StepStats]:
        """Solve the step's problem; return the input plan (m, T), or None if unsolved."""
        raise NotImplementedError

    def _fallback(self, psi, stats: StepStats) -> tuple[np.ndarray, str]:
        if self.plan_ is not None and self.plan_age_ + 1 < self.plan_.shape[1]:
            self.plan_age_ += 1
            return self.plan_[:, self.plan_age_], "shifted"
        self.plan_ = None
        return self.u_default_, "default"

    @staticmethod
    def solved(status: str) -> bool:
        return status in SOLVED_STATUSES

    def run_info(self) -> dict:
        m = self.model_
        return {
            "A_norm": float(m.A_norm_),
            "spectral_radius": float(m.spectral_radius_),
            "n_train": int(m.n_samples_),
            "ridge": float(self.ridge_),
            **self.heldout_,
        }
