r"""The numeric problem layer: condensed problem data and the solvers that take them.

A formulation emits its problem from numpy at every step, in one of two forms:

* :class:`QPData` ``(H, f, A, l, u)`` with optional simple bounds ``lb <= x <= ub``::

      minimise  1/2 x' H x + f' x + c0   subject to   l <= A x <= u

  (a row with ``l_i = u_i`` is an equality, ``l_i = -inf`` a one-sided row);
* :class:`ConeData` ``(P, q, A, b, cones)``, the conic form of Clarabel::

      minimise  1/2 x' P x + q' x + c0   subject to   b - A x in K

  with ``K`` the product of the cones named in ``cones``, in order:
  ``("zero", k)``, ``("nonneg", k)``, ``("soc", k)`` (the first entry of a
  second-order cone block bounds the 2-norm of the rest).

A :class:`Solver` (made by :func:`make_solver` from one :class:`SolverSettings`)
solves either form through the solver's *own public* Python API and returns a
:class:`SolveResult` with CVXPY's status names (so the tables keep their
vocabulary), the solution, the objective (``c0`` included) and the time the
solver reports. Nothing here touches CVXPY; CVXPY stays the modelling
reference of every formulation (``formulation: cvxpy``) and the oracle of the
tests.

Solvers, and what their reported time includes
----------------------------------------------
``DAQP`` (dense dual active set, QPs only)
    ``daqp.solve(H, f, A, bupper, blower, sense, **options)``; simple bounds
    are passed as DAQP's simple bounds, equality rows with ``sense = 5``.
    Time: ``setup_time + solve_time`` of DAQP's ``info`` (the setup
    factorises ``H`` and forms ``A R^-1`` at every call). :meth:`Solver.prepare`
    (DAQP's only) sets a ``daqp.Model`` up with the matrices of the next
    solve in the controller's update; that solve then passes only the new
    gradient and bounds (``Model.update``) and starts from an empty working
    set, as ``daqp.solve`` does. Its time: the wall time of that update plus
    DAQP's ``solve_time``; the setup is in :attr:`DAQPSolver.prepare_time_s`
    and in the update's time. With ``reuse`` the one model is updated in place
    at every solve and, with ``warm_start``, starts from the last working set.
    The objective is computed from ``x`` (with a singular ``H`` DAQP's
    ``fval`` is that of its proximal subproblem).
``OSQP`` (ADMM, QPs only)
    One ``osqp.OSQP`` object per solver: ``setup`` at the first solve, then
    ``update(q=, l=, u=, Px=, Ax=)`` in place (the sparsity pattern of ``H``
    and ``A`` is that of the first data's nonzeros; data with a nonzero
    outside it are set up anew) and warm-started from the last solution
    (OSQP's own ``warm_starting``) or from what :meth:`OSQPSolver.warm_start`
    was given. CVXPY's OSQP defaults (:data:`OSQP_DEFAULTS`) apply unless
    overridden. Time: ``info.run_time`` (setup on the first call, update
    afterwards, plus solve and polish), as CVXPY reports it.
``CLARABEL`` (interior point, QPs and SOCPs)
    ``clarabel.DefaultSolver(P, q, A, b, cones, settings)``. Time: the
    result's ``solve_time``. With ``reuse=False`` (default) every solve
    builds a new solver, whose ``solve_time`` is that call's setup
    (equilibration, symbolic factorisation) plus its solve: exactly the work
    of the call. With ``reuse=True`` the solver is kept and updated in place
    (``update(P=, q=, A=, b=)`` when ``is_data_update_allowed()``); Clarabel
    0.11 then reports, at every later solve, the first construction's setup
    plus that solve (its setup timer is never reset), and its public API has
    no separate setup time (only ``print_timers``, which writes to the
    process's standard output). So the reused figure is an upper bound, and
    is reported as such (``info["time_includes_first_setup"]``).
``ECOS`` (interior point, LPs and SOCPs)
    ``ecos.solve(c, G, h, dims, A, b, **options)``; a quadratic objective
    enters as an epigraph: ``1/2 ||F x||^2 <= t`` with ``F' F = P`` as the
    cone ``||(t - 1/2, F x)|| <= t + 1/2``. Time: ``tsetup + tsolve``
    (ECOS sets up its KKT system at every call; CVXPY's ``solve_time`` for
    ECOS is ``tsolve`` alone).

``optimal_inaccurate`` answers are re-checked (:func:`max_residual`): a
solution violating a constraint by more than :data:`INACCURATE_TOL` (relative
to ``1 + max |side|`` of the row) gets status ``inaccurate_rejected``. A
solver exception is status ``solver_error``; :meth:`Solver.solve` never raises.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import time

import numpy as np
import scipy.sparse as sp

from .base import SOLVED_STATUSES

__all__ = ["QPData", "ConeData", "SolverSettings", "SolveResult", "Solver", "make_solver", "SOLVERS",
           "OSQP_DEFAULTS", "INACCURATE_TOL", "max_residual", "qp_to_cone"]

#: Solvers of the numeric layer.
SOLVERS = ("DAQP", "OSQP", "CLARABEL", "ECOS")

#: An ``optimal_inaccurate`` solution is kept only if no constraint is violated by more than this.
INACCURATE_TOL = 1e-5

#: OSQP defaults CVXPY applies (tighter than OSQP's own 1e-3); a user option overrides each.
OSQP_DEFAULTS = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 10000, "polishing": True}

# status names: those of CVXPY (cvxpy.settings), so the tables keep their vocabulary
OPTIMAL, OPTIMAL_INACCURATE = "optimal", "optimal_inaccurate"
INFEASIBLE, INFEASIBLE_INACCURATE = "infeasible", "infeasible_inaccurate"
UNBOUNDED, UNBOUNDED_INACCURATE = "unbounded", "unbounded_inaccurate"
USER_LIMIT, SOLVER_ERROR = "user_limit", "solver_error"

#: DAQP exit flags (https://darnstrom.github.io/daqp/parameters; the map CVXPY uses).
_DAQP_STATUS = {1: OPTIMAL, 2: OPTIMAL, -1: INFEASIBLE, -2: SOLVER_ERROR, -3: UNBOUNDED,
                -4: USER_LIMIT, -5: SOLVER_ERROR, -6: INFEASIBLE}
#: OSQP >= 1 ``status_val`` (the map CVXPY uses).
_OSQP_STATUS = {1: OPTIMAL, 2: OPTIMAL_INACCURATE, 3: INFEASIBLE, 4: INFEASIBLE_INACCURATE,
                5: UNBOUNDED, 6: UNBOUNDED_INACCURATE, 7: USER_LIMIT, 8: USER_LIMIT,
                10: SOLVER_ERROR, 11: SOLVER_ERROR}
#: ECOS exit flags (the map CVXPY uses).
_ECOS_STATUS = {0: OPTIMAL, 1: INFEASIBLE, 2: UNBOUNDED, 10: OPTIMAL_INACCURATE, 11: INFEASIBLE_INACCURATE,
                12: UNBOUNDED_INACCURATE, -1: USER_LIMIT, -2: SOLVER_ERROR, -3: SOLVER_ERROR,
                -4: SOLVER_ERROR, -7: SOLVER_ERROR}
#: Clarabel status names (the map CVXPY uses, with ``InsufficientProgress`` as CVXPY's CLARABEL interface reads it).
_CLARABEL_STATUS = {"Solved": OPTIMAL, "PrimalInfeasible": INFEASIBLE, "DualInfeasible": UNBOUNDED,
                    "AlmostSolved": OPTIMAL_INACCURATE, "AlmostPrimalInfeasible": INFEASIBLE_INACCURATE,
                    "AlmostDualInfeasible": UNBOUNDED_INACCURATE, "MaxIterations": USER_LIMIT,
                    "MaxTime": USER_LIMIT, "NumericalError": SOLVER_ERROR,
                    "InsufficientProgress": OPTIMAL_INACCURATE}


@dataclass
class QPData:
    """``min 1/2 x'Hx + f'x + c0  s.t.  l <= A x <= u,  lb <= x <= ub`` (module docstring); dense arrays."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    c0: float = 0.0

    @property
    def n(self) -> int:
        return int(self.f.shape[0])

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, l, u)`` with the simple bounds appended as identity rows (for solvers without bounds)."""
        if self.lb is None and self.ub is None:
            return self.A, self.l, self.u
        n = self.n
        lb = np.full(n, -np.inf) if self.lb is None else np.asarray(self.lb, dtype=float)
        ub = np.full(n, np.inf) if self.ub is None else np.asarray(self.ub, dtype=float)
        return np.vstack([self.A, np.eye(n)]), np.concatenate([self.l, lb]), np.concatenate([self.u, ub])


@dataclass
class ConeData:
    """``min 1/2 x'Px + q'x + c0  s.t.  b - A x in K(cones)`` (module docstring); ``P`` may be ``None``."""

    P: np.ndarray | None
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    cones: list
    c0: float = 0.0

    @property
    def n(self) -> int:
        return int(self.q.shape[0])


def qp_to_cone(qp: QPData) -> ConeData:
    """The same problem in conic form: equality rows in the zero cone, the finite sides of the rest as ``nonneg``."""
    A, l, u = qp.rows()
    eq = np.isfinite(l) & np.isfinite(u) & (l == u)
    up = np.isfinite(u) & ~eq
    lo = np.isfinite(l) & ~eq
    blocks_A = [A[eq], A[up], -A[lo]]
    blocks_b = [u[eq], u[up], -l[lo]]
    cones = []
    if eq.any():
        cones.append(("zero", int(eq.sum())))
    if up.any() or lo.any():
        cones.append(("nonneg", int(up.sum() + lo.sum())))
    return ConeData(qp.H, qp.f, np.vstack(blocks_A), np.concatenate(blocks_b), cones, qp.c0)


def max_residual(data, x) -> float:
    """Largest constraint violation of ``x``, each row relative to ``1 + max |side|`` of that row."""
    x = np.asarray(x, dtype=float)
    if isinstance(data, QPData):
        A, l, u = data.rows()
        Ax = A @ x
        with np.errstate(invalid="ignore"):
            viol = np.maximum(np.where(np.isfinite(u), Ax - u, 0.0), np.where(np.isfinite(l), l - Ax, 0.0))
            scale = 1.0 + np.maximum(np.abs(Ax), np.maximum(np.where(np.isfinite(u), np.abs(u), 0.0),
                                                           np.where(np.isfinite(l), np.abs(l), 0.0)))
        return float(np.max(np.maximum(viol, 0.0) / scale)) if viol.size else 0.0
    slack = data.b - data.A @ x
    worst, i = 0.0, 0
    for kind, k in data.cones:
        blk = slack[i:i + k]
        side = 1.0 + float(np.max(np.abs(data.b[i:i + k]))) if k else 1.0
        if kind == "zero":
            v = float(np.max(np.abs(blk))) if k else 0.0
        elif kind == "nonneg":
            v = float(np.max(-blk)) if k else 0.0
        else:
            v = float(np.linalg.norm(blk[1:]) - blk[0])
        worst = max(worst, v / side)
        i += k
    return worst


def _checked_settings(name, options, warm_start, reuse, where: str) -> dict:
    """The fields of a :class:`SolverSettings`, normalised; a bad one raises ``ValueError`` naming ``where``."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{where}: expected a solver name, got {name!r}")
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(f"{where}.options: expected a mapping of the solver's own settings, got {options!r}")
    for key, value in (("warm_start", warm_start), ("reuse", reuse)):
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{where}.{key}: expected true or false, got {value!r}")
    return {"name": name.strip().upper(), "options": dict(options or {}), "warm_start": bool(warm_start),
            "reuse": bool(reuse)}


@dataclass(frozen=True)
class SolverSettings:
    """Everything that configures a solver, in one place: a controller's ``solver`` (and ``qp_solver``).

    A controller takes one of these for each solver it uses, or what
    :meth:`parse` reads as one: a solver name (``"CLARABEL"``), or a mapping
    with the fields below (``{name: CLARABEL, options: {max_iter: 50}}``; a
    mapping without ``name`` keeps the controller's default solver). The
    numeric layer (:func:`make_solver`) takes the names of :data:`SOLVERS`;
    a controller with ``formulation: cvxpy`` any installed CVXPY solver,
    the ``options`` then going to ``problem.solve``.

    Parameters
    ----------
    name : str
        The solver (case-insensitive, kept upper-case).
    options : dict
        The solver's own settings, by its own names (DAQP: ``eps_prox``,
        ``eta_prox``, ``iter_limit``, ...; OSQP: ``eps_abs``, ``max_iter``, ...
        over :data:`OSQP_DEFAULTS`; Clarabel: ``DefaultSettings`` fields;
        ECOS: ``feastol``, ``max_iters``, ...).
    warm_start : bool
        OSQP: start from the last solution or from what was given to
        :meth:`OSQPSolver.warm_start` (default); ``False``: from zero.
        DAQP with ``reuse``: start from the last solve's working set.
    reuse : bool
        Clarabel: keep one solver and update it in place (module docstring
        on what its time then includes); DAQP: keep one ``daqp.Model``
        for every solve (:class:`DAQPSolver`); default ``False``.
    """

    name: str = "DAQP"
    options: dict = field(default_factory=dict)
    warm_start: bool = True
    reuse: bool = False

    #: The keys of the mapping form (:meth:`parse`).
    FIELDS = ("name", "options", "warm_start", "reuse")

    def __post_init__(self):
        for key, value in _checked_settings(self.name, self.options, self.warm_start, self.reuse, "solver").items():
            object.__setattr__(self, key, value)

    @classmethod
    def parse(cls, value, where: str = "solver", default: str | None = None) -> "SolverSettings":
        """The settings that ``value`` stands for; a bad one raises ``ValueError`` naming ``where``.

        ``value`` is a :class:`SolverSettings` (kept), a solver name, or a
        mapping with keys from :attr:`FIELDS`; ``default`` is the name a
        mapping without ``name`` gets (the controller's default solver).
        """
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            spec = {"name": value}
        elif isinstance(value, Mapping):
            spec = dict(value)
            unknown = [k for k in spec if k not in cls.FIELDS]
            if unknown:
                raise ValueError(f"{where}: unknown key {unknown[0]!r}; expected keys from {list(cls.FIELDS)}")
            if "name" not in spec:
                if default is None:
                    raise ValueError(f"{where}: the mapping names no solver (key 'name'), got {value!r}")
                spec["name"] = default
        else:
            raise ValueError(f"{where}: expected a solver name or a mapping with keys from {list(cls.FIELDS)}, "
                             f"got {value!r}")
        full = {"options": None, "warm_start": True, "reuse": False, **spec}
        return cls(**_checked_settings(full["name"], full["options"], full["warm_start"], full["reuse"], where))

    def with_default_options(self, defaults: Mapping) -> "SolverSettings":
        """These settings with ``defaults`` under their own options (a given option wins)."""
        return replace(self, options={**dict(defaults), **self.options})


@dataclass
class SolveResult:
    """What a solve returns: CVXPY's status name, the solution (``None`` without one), objective, solver time."""

    status: str
    x: np.ndarray | None
    objective: float
    solver_time_s: float
    info: dict = field(default_factory=dict)


class Solver:
    """A solver of the numeric layer: :meth:`solve` takes :class:`QPData` or :class:`ConeData` and never raises."""

    settings: SolverSettings

    def __init__(self, settings: SolverSettings):
        self.settings = settings

    @property
    def keeps_state(self) -> bool:
        """Whether a solve depends on the solves before it (a warm start, a reused object).

        ``False``: the same data give the same result whatever was solved
        before (DAQP, ECOS, Clarabel without ``reuse``), so a caller may keep
        an earlier result instead of solving its data again.
        """
        return False

    def prepare(self, data) -> None:
        """Set up what depends only on ``data``'s matrices now (DAQP's factorisation); others do nothing.

        A controller calls it in its update, after the step, with the problem
        its next act will solve with new right sides; ``data``'s vectors are
        placeholders.
        """

    def solve(self, data) -> SolveResult:
        try:
            res = self._solve(data)
        except Exception as exc:  # noqa: BLE001 - a failed solve is a status, never an exception
            return SolveResult(SOLVER_ERROR, None, float("nan"), float("nan"), {"error": f"{type(exc).__name__}: {exc}"})
        if res.status == OPTIMAL_INACCURATE and res.x is not None:
            with np.errstate(all="ignore"):
                if not max_residual(data, res.x) <= INACCURATE_TOL:
                    res.status = "inaccurate_rejected"
        if res.status not in SOLVED_STATUSES:
            res.x = None
            if res.status in (INFEASIBLE, INFEASIBLE_INACCURATE):
                res.objective = float("inf")
            elif res.status in (UNBOUNDED, UNBOUNDED_INACCURATE):
                res.objective = -float("inf")
            elif res.status != "inaccurate_rejected":
                res.objective = float("nan")
        return res

    def _solve(self, data) -> SolveResult:
        raise NotImplementedError


def _objective(P, q, c0, x) -> float:
    val = float(q @ x) + c0
    if P is not None:
        val += 0.5 * float(x @ (P @ x))
    return val


class DAQPSolver(Solver):
    """DAQP through ``daqp.solve``, or through a kept ``daqp.Model`` (module docstring).

    ``reuse=False`` (default): a solve is that of ``daqp.solve`` on the data,
    except right after :meth:`prepare` was given the same ``H``, ``A`` and
    row kinds: then the model set up there takes only the new gradient and
    bounds (``Model.update``) and solves from an empty working set, so the
    act skips the factorisation (``H = R'R``, ``M = A R^-1``). A prepared
    model serves one solve; :attr:`keeps_state` is False.
    ``reuse=True``: every solve goes through the one model, updated in
    place (``H`` and ``A`` only when they differ from the ones it holds),
    and with ``warm_start`` it starts from the last solve's working set.
    """

    def __init__(self, settings: SolverSettings):
        super().__init__(settings)
        self._model = None
        self._held = None       # copies of (H, A, sense) the model was set up or updated with
        self._fresh = False     # reuse=False: the model was prepared and has not solved since
        self.prepare_time_s = 0.0

    @property
    def keeps_state(self) -> bool:
        """With ``reuse``: the kept model (its working set, matrices updated in place, not set up anew)."""
        return bool(self.settings.reuse)

    @staticmethod
    def _parts(data) -> tuple:
        """``(H, f, A, upper, lower, sense)`` in DAQP's form: simple bounds first, equality rows ``sense = 5``."""
        if not isinstance(data, QPData):
            raise TypeError("DAQP solves QPs only (QPData)")
        n = data.n
        A = np.ascontiguousarray(data.A, dtype=float)
        upper, lower = np.asarray(data.u, dtype=float), np.asarray(data.l, dtype=float)
        sense = np.zeros(A.shape[0], dtype=np.intc)
        sense[np.isfinite(lower) & (lower == upper)] = 5   # equality rows
        if data.lb is not None or data.ub is not None:     # DAQP reads the leading entries as simple bounds
            lb = np.full(n, -np.inf) if data.lb is None else np.asarray(data.lb, dtype=float)
            ub = np.full(n, np.inf) if data.ub is None else np.asarray(data.ub, dtype=float)
            upper, lower = np.concatenate([ub, upper]), np.concatenate([lb, lower])
            sense = np.concatenate([np.zeros(n, dtype=np.intc), sense])
        return (np.ascontiguousarray(data.H, dtype=float), np.ascontiguousarray(data.f, dtype=float), A,
                np.ascontiguousarray(upper), np.ascontiguousarray(lower), sense)

    def _holds(self, H, A, sense) -> bool:
        """Whether the model holds exactly these ``H``, ``A`` and row kinds."""
        return self._fits(A, sense) and np.array_equal(self._held[0], H) and np.array_equal(self._held[1], A)

    def _fits(self, A, sense) -> bool:
        """Whether the model's sizes and row kinds are these (so ``Model.update`` can take the new matrices)."""
        held = self._held
        return held is not None and held[1].shape == A.shape and np.array_equal(held[2], sense)

    def _setup(self, H, f, A, upper, lower, sense) -> None:
        """A new model set up with these data (none if DAQP's setup fails: the solve then takes ``daqp.solve``)."""
        import daqp

        model = daqp.Model()
        model.settings = dict(self.settings.options)
        flag, _ = model.setup(H, f, A, upper, lower, sense)
        if flag < 0:
            self._model, self._held = None, None
        else:
            self._model, self._held = model, (H.copy(), A.copy(), sense.copy())

    def _take(self, H, f, A, upper, lower, sense, holds: bool | None = None) -> str:
        """Make the model hold ``H`` and ``A``: kept, updated in place (``reuse``, same sizes) or set up anew.

        ``holds``: whether it holds them already, when the caller has compared them (one comparison per solve).
        """
        if self._holds(H, A, sense) if holds is None else holds:
            return "kept"
        if self.settings.reuse and self._fits(A, sense):
            self._model.update(H=H, A=A)          # the working set is kept (the warm start)
            self._held = (H.copy(), A.copy(), sense.copy())
            return "updated"
        self._setup(H, f, A, upper, lower, sense)
        return "setup"

    def prepare(self, data) -> None:
        """Factorise ``data``'s ``H`` and ``A`` now, before the solve that needs them.

        For a controller's update (after the step): its next :meth:`solve`
        with the same ``H``, ``A`` and row kinds then only takes the new
        gradient and bounds. ``data``'s gradient and bounds are placeholders
        (any finite numbers). Without ``reuse`` the model is set up anew, so
        that solve starts as ``daqp.solve`` does. The time is in
        :attr:`prepare_time_s`.
        """
        t0 = time.perf_counter()
        H, f, A, upper, lower, sense = self._parts(data)
        if self.settings.reuse:
            self._take(H, f, A, upper, lower, sense)
        else:
            self._setup(H, f, A, upper, lower, sense)
        self._fresh = self._model is not None
        self.prepare_time_s = time.perf_counter() - t0

    def _solve(self, data) -> SolveResult:
        import daqp

        H, f, A, upper, lower, sense = self._parts(data)
        reuse = self.settings.reuse
        prepared, self._fresh = self._fresh, False
        holds = (reuse or prepared) and self._holds(H, A, sense)
        if reuse or (prepared and holds):
            t0 = time.perf_counter()
            path = "prepared" if prepared and holds else self._take(H, f, A, upper, lower, sense, holds)
            if self._model is not None:
                warm = reuse and self.settings.warm_start
                flag = self._model.update(f=f, bupper=upper, blower=lower, **({} if warm else {"sense": sense}))
                t_update = time.perf_counter() - t0
                if flag >= 0:
                    x, _, flag, info = self._model.solve()
                    return self._result(H, f, data.c0, x, flag, info, t_update, path)
            self._model, self._held = None, None
        x, _, flag, info = daqp.solve(H, f, A, upper, lower, sense, **self.settings.options)
        return self._result(H, f, data.c0, x, flag, info, float(info["setup_time"]), "solve")

    @staticmethod
    def _result(H, f, c0, x, flag, info, t_before: float, path: str) -> SolveResult:
        """The result; ``t_before`` is the time before DAQP's solve, kept as ``info["setup_time"]``.

        That is ``daqp.solve``'s setup on the ``"solve"`` path, and on the model's paths the wall time
        of making the model hold the data (``Model.update``, with a setup or a matrix update if needed).
        """
        status = _DAQP_STATUS.get(int(flag), SOLVER_ERROR)
        x = np.array(x, dtype=float) if status in SOLVED_STATUSES else None
        obj = _objective(H, f, c0, x) if x is not None else float("nan")
        return SolveResult(status, x, obj, t_before + float(info["solve_time"]),
                           {"setup_time": t_before, "solve_time": float(info["solve_time"]),
                            "iterations": int(info["iterations"]), "path": path})


class _Pattern:
    """A fixed CSC sparsity pattern (the structural nonzeros of a dense matrix) and its values in CSC order."""

    def __init__(self, M: np.ndarray, upper: bool = False):
        mask = np.asarray(M) != 0
        if upper:
            mask = np.triu(mask)
        self.mask = mask
        self.cols, self.rows = np.nonzero(mask.T)              # column-major: by column, then row
        self.shape = M.shape
        self.upper = upper

    def covers(self, M: np.ndarray) -> bool:
        """Whether every nonzero of ``M`` (of its upper triangle if ``upper``) lies in the pattern."""
        outside = np.triu(~self.mask) if self.upper else ~self.mask
        return not np.any(np.asarray(M)[outside])

    def values(self, M: np.ndarray) -> np.ndarray:
        return np.asarray(M, dtype=float)[self.rows, self.cols]

    def csc(self, M: np.ndarray) -> sp.csc_matrix:
        ptr = np.concatenate([[0], np.cumsum(np.bincount(self.cols, minlength=self.shape[1]))])
        return sp.csc_matrix((self.values(M), self.rows.astype(np.int32), ptr.astype(np.int32)), shape=self.shape)


class OSQPSolver(Solver):
    """OSQP through one ``osqp.OSQP`` object, updated in place and warm-started (module docstring).

    ``last_y`` holds the duals of the last solve that found a solution (``None`` after one that did not).
    """

    keeps_state = True   # warm-started from its last iterate (or what warm_start gave)

    def __init__(self, settings: SolverSettings):
        super().__init__(settings)
        self._osqp = None
        self._shape = None
        self._ws = None
        self._P = self._A = None
        self.last_y = None

    @property
    def shape(self) -> tuple[int, int] | None:
        """``(variables, constraint rows)`` of the problem set up (simple bounds as rows), ``None`` before."""
        return self._shape

    def warm_start(self, x: np.ndarray | None = None, y: np.ndarray | None = None) -> None:
        """Start the next solve from ``x`` (primal) and ``y`` (dual; zero when only ``x`` is given)."""
        self._ws = (None if x is None else np.array(x, dtype=float), None if y is None else np.array(y, dtype=float))

    def _solve(self, data) -> SolveResult:
        import osqp

        if not isinstance(data, QPData):
            raise TypeError("OSQP solves QPs only (QPData)")
        A, l, u = data.rows()
        l = np.where(np.isfinite(l), l, -np.inf)
        u = np.where(np.isfinite(u), u, np.inf)
        shape = (data.n, A.shape[0])
        fresh = (self._osqp is None or self._shape != shape or not self._P.covers(data.H)
                 or not self._A.covers(A))
        if fresh:
            # the sparsity pattern is that of this data (a later nonzero outside it means a new setup)
            opts = {**OSQP_DEFAULTS, **self.settings.options}
            opts.setdefault("verbose", False)
            opts["warm_starting"] = bool(self.settings.warm_start)
            self._P, self._A = _Pattern(data.H, upper=True), _Pattern(A)
            solver = osqp.OSQP()
            solver.setup(P=self._P.csc(data.H), q=np.asarray(data.f, dtype=float), A=self._A.csc(A), l=l, u=u,
                         **opts)
            self._osqp, self._shape = solver, shape
            self._Px = self._P.values(data.H)
        else:
            solver = self._osqp
            Px = self._P.values(data.H)
            kw = {"q": np.asarray(data.f, dtype=float), "l": l, "u": u, "Ax": self._A.values(A)}
            if not np.array_equal(Px, self._Px):
                kw["Px"] = Px
                self._Px = Px
            solver.update(**kw)
        if self._ws is not None:
            x0, y0 = self._ws
            self._ws = None
            kw = {}
            if x0 is not None:
                kw["x"] = x0
            kw["y"] = y0 if y0 is not None else np.zeros(shape[1])
            solver.warm_start(**kw)
        res = solver.solve(raise_error=False)
        inf = res.info
        status = _OSQP_STATUS.get(int(inf.status_val), SOLVER_ERROR)
        x = np.array(res.x, dtype=float) if status in SOLVED_STATUSES else None
        self.last_y = np.array(res.y, dtype=float) if x is not None else None
        obj = _objective(data.H, data.f, data.c0, x) if x is not None else float("nan")
        return SolveResult(status, x, obj, float(inf.run_time),
                           {"setup_time": float(inf.setup_time), "solve_time": float(inf.solve_time),
                            "update_time": float(inf.update_time), "polish_time": float(inf.polish_time),
                            "iterations": int(inf.iter)})


class ClarabelSolver(Solver):
    """Clarabel through ``clarabel.DefaultSolver`` (module docstring)."""

    keeps_state = property(lambda self: bool(self.settings.reuse), doc="With ``reuse``: the kept, updated solver.")

    def __init__(self, settings: SolverSettings):
        super().__init__(settings)
        import clarabel

        self._clarabel = clarabel
        st = clarabel.DefaultSettings()
        st.verbose = False
        for key, val in settings.options.items():
            if not hasattr(st, key):
                raise ValueError(f"solver.options: Clarabel has no setting {key!r}")
            setattr(st, key, val)
        self._st = st
        self._solver = None
        self._key = None

    def _cones(self, cones):
        c = self._clarabel
        kinds = {"zero": c.ZeroConeT, "nonneg": c.NonnegativeConeT, "soc": c.SecondOrderConeT}
        return [kinds[kind](int(k)) for kind, k in cones]

    def _solve(self, data) -> SolveResult:
        cd = qp_to_cone(data) if isinstance(data, QPData) else data
        n = cd.n
        P = np.zeros((n, n)) if cd.P is None else cd.P
        Pc = sp.csc_matrix(np.triu(P))
        Ac = sp.csc_matrix(cd.A)
        key = (tuple(cd.cones), Pc.indices.tobytes(), Pc.indptr.tobytes(), Ac.indices.tobytes(), Ac.indptr.tobytes())
        reused = (self.settings.reuse and self._solver is not None and key == self._key
                  and self._solver.is_data_update_allowed())
        if reused:
            self._solver.update(P=Pc.data, q=np.asarray(cd.q, dtype=float), A=Ac.data, b=np.asarray(cd.b, dtype=float))
            solver = self._solver
        else:
            solver = self._clarabel.DefaultSolver(Pc, np.asarray(cd.q, dtype=float), Ac, np.asarray(cd.b, dtype=float),
                                                  self._cones(cd.cones), self._st)
            if self.settings.reuse:
                self._solver, self._key = solver, key
        res = solver.solve()
        status = _CLARABEL_STATUS.get(str(res.status), SOLVER_ERROR)
        x = np.array(res.x, dtype=float) if status in SOLVED_STATUSES else None
        obj = _objective(cd.P, cd.q, cd.c0, x) if x is not None else float("nan")
        return SolveResult(status, x, obj, float(res.solve_time),
                           {"iterations": int(res.iterations), "time_includes_first_setup": bool(reused)})


class ECOSSolver(Solver):
    """ECOS through ``ecos.solve`` (module docstring); a quadratic objective enters as an epigraph cone."""

    _factor_of = None   # (P's bytes, F) of the last factorisation: the Hessian is often the same step after step

    def _factor(self, P) -> np.ndarray:
        """``F`` with ``F' F = P`` (P symmetric PSD) from its eigendecomposition, kept while ``P`` is unchanged."""
        P = np.ascontiguousarray(P, dtype=float)
        key = (P.shape, P.tobytes())
        if self._factor_of is None or self._factor_of[0] != key:
            w, V = np.linalg.eigh(0.5 * (P + P.T))
            keep = w > 1e-14 * max(1.0, float(np.max(np.abs(w))))
            self._factor_of = (key, (V[:, keep] * np.sqrt(w[keep])).T)   # F' F = P (up to round-off)
        return self._factor_of[1]

    _matrices_of = None   # (key, (G, A_eq, dims, rows)) of the last constraint matrices: often unchanged too

    def _solve(self, data) -> SolveResult:
        import ecos

        cd = qp_to_cone(data) if isinstance(data, QPData) else data
        n = cd.n
        A, b = np.asarray(cd.A, dtype=float), np.asarray(cd.b, dtype=float)
        quad = cd.P is not None and np.any(cd.P)
        A = np.ascontiguousarray(A)
        key = (A.shape, A.tobytes(), tuple(cd.cones), None if not quad else np.ascontiguousarray(cd.P).tobytes())
        if self._matrices_of is None or self._matrices_of[0] != key:
            self._matrices_of = (key, self._matrices(cd, A, quad))
        G, A_eq, dims, (eq, lin, socs, hq) = self._matrices_of[1]
        h = np.concatenate([b[lin]] + [b[r] for r in socs] + ([hq] if quad else []))
        c = np.concatenate([cd.q, [1.0]]) if quad else np.asarray(cd.q, dtype=float)
        opts = {"verbose": False, **self.settings.options}
        if eq.size:
            sol = ecos.solve(c, G, h, dims, A_eq, b[eq], **opts)
        else:
            sol = ecos.solve(c, G, h, dims, **opts)
        info = sol["info"]
        timing = info["timing"]
        status = _ECOS_STATUS.get(int(info["exitFlag"]), SOLVER_ERROR)
        x = np.array(sol["x"][:n], dtype=float) if status in SOLVED_STATUSES else None
        obj = _objective(cd.P, cd.q, cd.c0, x) if x is not None else float("nan")
        return SolveResult(status, x, obj, float(timing["tsetup"]) + float(timing["tsolve"]),
                           {"setup_time": float(timing["tsetup"]), "solve_time": float(timing["tsolve"]),
                            "iterations": int(info["iter"])})

    def _matrices(self, cd: ConeData, A: np.ndarray, quad: bool):
        """ECOS's ``G``, ``A`` (equalities), ``dims`` and the row split of ``cd``; rebuilt only when they change.

        Returns ``(G, A_eq, dims, (eq, lin, socs, hq))``: the rows of ``cd``
        in the zero, nonnegative and second-order cones and, with a quadratic
        objective, the constant part ``hq`` of its epigraph cone.
        """
        n = cd.n
        i, eq, lin, socs = 0, [], [], []
        for kind, k in cd.cones:
            rows = np.arange(i, i + k)
            if kind == "zero":
                eq.append(rows)
            elif kind == "nonneg":
                lin.append(rows)
            else:
                socs.append(rows)
            i += k
        eq = np.concatenate(eq) if eq else np.zeros(0, dtype=int)
        lin = np.concatenate(lin) if lin else np.zeros(0, dtype=int)
        nx = n + 1 if quad else n
        pad = (lambda M: np.hstack([M, np.zeros((M.shape[0], 1))])) if quad else (lambda M: M)
        G_blocks = [pad(A[lin])] + [pad(A[r]) for r in socs]
        q_dims = [len(r) for r in socs]
        hq = None
        if quad:
            F = self._factor(cd.P)
            k = F.shape[0]
            # 1/2 ||F x||^2 <= t  <=>  ||(t - 1/2, F x)|| <= t + 1/2  ((t + 1/2)^2 - (t - 1/2)^2 = 2 t);
            # ECOS: h - G z in SOC, so h - G z = (t + 1/2, t - 1/2, F x)
            Gq = np.zeros((k + 2, nx))
            Gq[0, n] = -1.0                                          # t + 1/2
            Gq[1, n] = -1.0                                          # t - 1/2
            Gq[2:, :n] = -F
            hq = np.zeros(k + 2)
            hq[0], hq[1] = 0.5, -0.5
            G_blocks.append(Gq)
            q_dims.append(k + 2)
        G = sp.csc_matrix(np.vstack(G_blocks))
        A_eq = sp.csc_matrix(pad(A[eq])) if eq.size else None
        dims = {"l": int(lin.size), "q": q_dims, "e": 0}
        return G, A_eq, dims, (eq, lin, socs, hq)


_CLASSES = {"DAQP": DAQPSolver, "OSQP": OSQPSolver, "CLARABEL": ClarabelSolver, "ECOS": ECOSSolver}


def make_solver(settings: SolverSettings) -> Solver:
    """A new solver (with its own state: OSQP's and a reused Clarabel's object) for ``settings``."""
    if settings.name not in _CLASSES:
        raise ValueError(f"solver: expected one of {list(SOLVERS)} for the numeric formulation, got {settings.name!r}")
    return _CLASSES[settings.name](settings)
