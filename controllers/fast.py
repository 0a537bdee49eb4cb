r"""Fast re-solves of a DPP problem: canonicalise once, then only numbers move.

Why
---
``problem.solve()`` on a DPP problem skips the expensive symbolic
canonicalisation after the first call, but every call still walks the whole
reduction chain in Python: it rebuilds the parameter vector, forms new SciPy
matrices, re-formats them for the solver (splits, negations, CSC
conversions), inverts the chain to reach the variables, and evaluates the
objective expression. For the small problems of this suite (a few hundred
variables) that is 1-3 ms per solve, as much as or more than the solver itself.

What :class:`FastProblem` does
------------------------------
Once, at construction:

1. ``problem.get_problem_data(solver, enforce_dpp=True)`` gives the
   parametrised cone program ``data["param_prob"]`` (``A(p) x + b(p) in K``,
   objective ``1/2 x' P(p) x + q(p)' x + d(p)``) and the reduction chain. Its
   reduced tensors (``reduced_A``, ``reduced_P``, ``q``) map the parameter
   vector ``p~ = [vec(p); 1]`` *linearly* to the nonzero values of the
   matrices, whose sparsity pattern does not depend on ``p``.
2. Those tensors are rearranged into one CSR matrix ``R`` whose product
   ``R @ p~`` is, in one call, every array the solver takes, already in the
   solver's layout and sign convention (ECOS: ``c, G, h, A, b``;
   Clarabel: ``triu(P), q, A, b``; OSQP: ``triu(P), q, A, l, u``; DAQP:
   the same values, scattered into dense ``H`` and ``A`` kept between
   solves, with CVXPY's constant variable bounds as simple bounds). The
   index arrays of the solver's CSC matrices are computed once.
3. The map from the solver's primal vector back to each CVXPY ``Variable``
   is found by pushing probe vectors (``x = 1, ..., n`` and its negative)
   through the chain's own ``invert`` (``ConeMatrixStuffing``,
   ``CvxAttr2Constr``, ...) and verified with a random probe: each
   variable's value is a selection ``x[idx]``, followed for sign-constrained
   variables by the projection the chain applies (``nonneg``: ``max(x, 0)``,
   as ``Leaf.project``). The objective's map is probed the same way.

Per solve: fill ``p~`` from the ``Parameter`` values, one sparse
matrix-vector product, the solver call through its own Python API (ECOS
``_ecos.csolve``; a Clarabel ``DefaultSolver`` updated in place with
``update(P=, q=, A=, b=)``; an ``osqp.OSQP`` object updated with
``update(q=, l=, u=, Px=, Ax=)`` and warm-started), then ``x[idx]`` into
each variable (``Variable.save_value``, as CVXPY's own ``unpack`` does) and
the problem's status, value and ``solver_stats``. Dual values are not set.

Contract (that of :func:`controllers.mpc.solve_problem`)
--------------------------------------------------------
:meth:`FastProblem.solve` never raises and returns ``(status, solver_time_s)``
with CVXPY's status names; an ``optimal_inaccurate`` answer is re-checked with
the same residual test and becomes ``inaccurate_rejected`` when it fails.
A problem this class cannot handle natively (another solver, exponential or
semidefinite cones, variable bounds, attributes that reshape parameters) is
solved through :func:`solve_problem` instead (``native`` is then ``False``
and ``fallback_reason`` says why), so the contract holds for every problem.

Parameter updates
-----------------
:func:`assign` sets a ``Parameter`` with the checks that matter (shape, sign)
in 1-10 us; CVXPY's ``param.value = v`` costs 60-80 us whatever the
parameter (it projects and compares with ``allclose``), which for ``rkmpc``
(about 19 assignments a step) was more than 1 ms per step.

Solver time
-----------
``solver_time_s`` is the time the solver itself reports for the whole call:

* ECOS: ``tsetup + tsolve`` (its ``runtime``). CVXPY's
  ``solver_stats.solve_time`` for ECOS is ``tsolve`` alone, so
  :func:`solve_problem` reports less for the same work; the setup (KKT
  assembly, ordering, symbolic factorisation) is redone by ECOS every call.
* Clarabel: ``solve_time`` of the result. A new ``DefaultSolver`` times its
  setup (equilibration, KKT symbolic factorisation) into the first
  ``solve_time``; a solver updated in place (``reuse_solver=True``) reports,
  at every later solve, that first setup again plus the solve (its setup
  timer is never reset; measured with clarabel 0.11). The first setup is
  read once from Clarabel's timer report and subtracted, so the figure is
  the time of this solve. The in-place ``update`` is not timed by Clarabel.
  (CVXPY's own path with its default ``warm_start=True`` reuses its cached
  Clarabel solver the same way, so :func:`solve_problem` reports the first
  setup inside every Clarabel solve time.)
* OSQP: ``run_time`` (``setup`` on the first call, ``update`` afterwards,
  plus ``solve`` and ``polish``), as CVXPY reports it.
* DAQP: ``setup_time + solve_time`` of its ``info`` (DAQP sets up its
  factorisations at every call).

:attr:`FastProblem.info` holds the breakdown (setup, solve, iterations).
"""
from __future__ import annotations

import math
import time
import warnings

import cvxpy as cp
import cvxpy.settings as s
import numpy as np
import scipy.sparse as sp
from cvxpy.problems.problem import SolverStats

__all__ = ["FastProblem", "NATIVE_SOLVERS", "assign", "timed_solve"]

#: Solvers called natively; any other goes through :func:`solve_problem`.
NATIVE_SOLVERS = ("ECOS", "CLARABEL", "OSQP", "DAQP")

#: DAQP exit flags (CVXPY's ``DAQP.STATUS_MAP``).
_DAQP_STATUS = {1: s.OPTIMAL, 2: s.OPTIMAL, -1: s.INFEASIBLE, -2: s.SOLVER_ERROR, -3: s.UNBOUNDED,
                -4: s.USER_LIMIT, -5: s.SOLVER_ERROR, -6: s.INFEASIBLE}

_CONSTANT_ID = -1  # cvxpy.lin_ops.lin_op.CONSTANT_ID: the column of the constant 1 in the parameter vector

_ECOS_STATUS = {0: s.OPTIMAL, 1: s.INFEASIBLE, 2: s.UNBOUNDED, 10: s.OPTIMAL_INACCURATE,
                11: s.INFEASIBLE_INACCURATE, 12: s.UNBOUNDED_INACCURATE, -1: s.USER_LIMIT,
                -2: s.SOLVER_ERROR, -3: s.SOLVER_ERROR, -4: s.SOLVER_ERROR, -7: s.SOLVER_ERROR}

#: OSQP >= 1 status values (cvxpy's ``OSQP.STATUS_MAP``).
_OSQP_STATUS = {1: s.OPTIMAL, 2: s.OPTIMAL_INACCURATE, 3: s.INFEASIBLE, 4: s.INFEASIBLE_INACCURATE,
                5: s.UNBOUNDED, 6: s.UNBOUNDED_INACCURATE, 7: s.USER_LIMIT, 8: s.USER_LIMIT,
                10: s.SOLVER_ERROR, 11: s.SOLVER_ERROR}

#: OSQP defaults CVXPY applies (tighter than OSQP's own 1e-3); a user option overrides each.
OSQP_DEFAULTS = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 10000, "polishing": True}


_TIME_UNITS = {"ns": 1e-9, "us": 1e-6, "\u00b5s": 1e-6, "\u03bcs": 1e-6, "ms": 1e-3, "s": 1.0}


def _clarabel_setup_time(solver) -> float | None:
    """The ``setup`` timer of a Clarabel solver (seconds), read from its timer report; None if unreadable."""
    import re

    import os
    import sys
    import tempfile

    # print_timers writes to the process's standard output whatever print_to_* says: catch fd 1
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        return None
    try:
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            os.dup2(tmp.fileno(), 1)
            try:
                solver.print_timers()
            finally:
                os.dup2(saved, 1)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", errors="replace")
    except Exception:  # an API without the timer report
        return None
    finally:
        os.close(saved)
    match = re.search(r"^setup\s*:\s*([0-9.eE+-]+)\s*(ns|us|\u00b5s|\u03bcs|ms|s)\b", text, flags=re.M)
    if not match:
        return None
    return float(match.group(1)) * _TIME_UNITS[match.group(2)]


class _Unsupported(Exception):
    """The problem or solver has a feature the native path does not handle."""


def _placeholder(p: cp.Parameter) -> np.ndarray:
    """A value that satisfies the usual attributes, to canonicalise before values are set."""
    if p.attributes.get("pos"):
        return np.ones(p.shape)
    if p.attributes.get("neg"):
        return -np.ones(p.shape)
    if p.attributes.get("PSD") or p.attributes.get("symmetric") or p.attributes.get("diag"):
        return np.eye(p.shape[0])
    return np.zeros(p.shape)


class FastProblem:
    """A DPP problem compiled once for repeated solves (see the module docstring).

    Parameters
    ----------
    problem : cvxpy.Problem
        A DPP problem. Its ``Parameter`` s are read at every :meth:`solve`;
        its ``Variable`` s receive the solution, as after ``problem.solve()``.
        Parameters without a value at construction get a placeholder while
        the problem is canonicalised, then ``None`` again.
    solver : str
        ``"ECOS"``, ``"CLARABEL"``, ``"OSQP"`` or ``"DAQP"`` natively; any other installed
        CVXPY solver through :func:`~controllers.mpc.solve_problem`.
    options : dict, optional
        Solver options, as for ``problem.solve(solver=..., **options)``
        (ECOS keywords; Clarabel settings names; OSQP settings, with CVXPY's
        OSQP defaults :data:`OSQP_DEFAULTS` where not given).
    reuse_solver : bool
        Clarabel: keep one solver object and ``update`` its data (default);
        ``False`` builds a new ``DefaultSolver`` per solve. OSQP always keeps its object.
    warm_start : bool
        OSQP: start from the previous solution, or from what
        :meth:`set_warm_start` was given (default ``True``).

    Attributes
    ----------
    native : bool
        ``True`` when solved through the solver's own API.
    status : str
        Status of the last solve (also ``problem.status``).
    objective : float
        Optimal value of the last solve (also ``problem.value``); ``inf`` when
        infeasible, NaN on a solver error.
    solver_time_s : float
        Solver-reported time of the last solve (module docstring).
    info : dict
        ``setup_time``, ``solve_time``, ``iterations`` of the last solve.
    n_vars, n_constraints : int
        Size of the solver's problem.
    """

    def __init__(self, problem: cp.Problem, solver: str, options: dict | None = None, *,
                 reuse_solver: bool = True, warm_start: bool = True):
        self.problem = problem
        self.solver = str(solver).upper()
        self.options = dict(options or {})
        self.reuse_solver = bool(reuse_solver)
        self.warm_start = bool(warm_start)
        self.status: str | None = None
        self.objective = float("nan")
        self.solver_time_s = float("nan")
        self.info: dict = {}
        self.native = False
        self.fallback_reason = ""
        self.n_vars = self.n_constraints = 0
        self._variables = list(problem.variables())
        self._ws_x = None
        self._ws_y = None
        if self.solver in NATIVE_SOLVERS:
            try:
                self._compile()
                self.native = True
            except _Unsupported as exc:
                self.fallback_reason = str(exc)
        else:
            self.fallback_reason = f"solver {self.solver} has no native path"

    # ------------------------------------------------------------ compile
    def _compile(self) -> None:
        problem = self.problem
        if not problem.is_dcp(dpp=True):
            raise _Unsupported("problem is not DPP")
        unset = [p for p in problem.parameters() if p.value is None]
        try:
            for p in unset:
                p.value = _placeholder(p)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                data, chain, inverse_data = problem.get_problem_data(self.solver, enforce_dpp=True)
        except cp.SolverError as exc:
            raise _Unsupported(f"canonicalisation failed: {exc}") from exc
        finally:
            for p in unset:
                p.value = None
        pp = data[s.PARAM_PROB]
        dims = pp.cone_dims
        if dims.exp or dims.psd or getattr(dims, "p3d", None) or getattr(dims, "pnd", None):
            raise _Unsupported("exponential, semidefinite or power cones")
        if getattr(pp, "lb_tensor", None) is not None or getattr(pp, "ub_tensor", None) is not None:
            raise _Unsupported("variable bounds in the cone program")
        # constant variable bounds (CVXPY moves nonneg/nonpos attributes there for solvers that take bounds)
        lb, ub = data.get(s.LOWER_BOUNDS), data.get(s.UPPER_BOUNDS)
        if (lb is not None or ub is not None) and self.solver != "DAQP":
            raise _Unsupported(f"variable bounds for {self.solver}")
        self._var_bounds = (lb, ub)
        if self.solver in ("OSQP", "DAQP") and dims.soc:
            raise _Unsupported(f"second-order cones for {self.solver}")
        if self.solver == "OSQP":
            import osqp

            if int(str(osqp.__version__).split(".")[0]) < 1:
                raise _Unsupported("OSQP < 1.0 (other status codes and API)")
        n = int(pp.x.size)
        self.n_vars = n
        self._zero, self._nonneg, self._soc = int(dims.zero), int(dims.nonneg), [int(k) for k in dims.soc]
        m = self._zero + self._nonneg + sum(self._soc)
        self.n_constraints = m

        # -- the parameter vector [vec(p); 1]
        by_id = {p.id: p for p in problem.parameters()}
        self._pvec = np.zeros(pp.total_param_size + 1)
        self._pspec = []
        for pid, col in pp.param_id_to_col.items():
            if pid == _CONSTANT_ID:
                self._pvec[col] = 1.0
                continue
            if pid not in by_id:
                raise _Unsupported("a parameter was replaced during canonicalisation")
            self._pspec.append((by_id[pid], col, col + pp.param_id_to_size[pid]))

        # -- entries of [A | b] (cone program A x + b in K) as rows of a CSR tensor
        rA = pp.reduced_A
        rA.cache()
        if rA.problem_data_index is None:
            raise _Unsupported("no constraints")
        RA = sp.csr_array(rA.reduced_mat)
        indices, indptr, shape = rA.problem_data_index
        if tuple(shape) != (m, n + 1):
            raise _Unsupported(f"unexpected constraint data shape {shape}")
        cols = np.repeat(np.arange(n + 1), np.diff(indptr))
        rows = np.asarray(indices, dtype=np.int64)
        is_b = cols == n
        kA = np.flatnonzero(~is_b)
        kb = np.flatnonzero(is_b)
        # objective: q tensor rows 0..n-1 -> q, row n -> constant d
        Rq = sp.csr_array(pp.q)
        if Rq.shape[0] != n + 1:
            raise _Unsupported("unexpected objective data shape")
        blocks = [Rq]
        off = n + 1
        self._sl_q = slice(0, n)
        self._i_d = n
        # quadratic part, upper triangle (P is symmetric)
        self._P = None
        if pp.P is not None:
            if self.solver == "ECOS":
                raise _Unsupported("quadratic objective for ECOS")
            rP = pp.reduced_P
            rP.cache()
            if rP.problem_data_index is not None:
                RP = sp.csr_array(rP.reduced_mat)
                p_ind, p_ptr, p_shape = rP.problem_data_index
                p_cols = np.repeat(np.arange(p_shape[1]), np.diff(p_ptr))
                p_rows = np.asarray(p_ind, dtype=np.int64)
                keep = np.flatnonzero(p_rows <= p_cols)
                Pcsc, order = self._csc_pattern(p_rows[keep], p_cols[keep], n, n)
                blocks.append(RP[keep[order]])
                self._sl_P = slice(off, off + Pcsc.nnz)
                off += Pcsc.nnz
                self._P = Pcsc
        if self._P is None and self.solver != "ECOS":
            self._P = sp.csc_matrix((n, n))
            self._sl_P = slice(off, off)

        def rows_block(first, count, sign):
            """CSC pattern + value rows for the A-entries in rows [first, first + count), times sign."""
            k = kA[(rows[kA] >= first) & (rows[kA] < first + count)]
            M, order = self._csc_pattern(rows[k] - first, cols[k], count, n)
            return M, sign * RA[k[order]]

        def vec_block(first, count):
            """Dense vector of the b-entries in rows [first, first + count), as a value tensor."""
            k = kb[(rows[kb] >= first) & (rows[kb] < first + count)]
            T = sp.csr_array((np.ones(k.size), (rows[k] - first, np.arange(k.size))), shape=(count, k.size))
            return sp.csr_array(T @ RA[k])

        if self.solver == "ECOS":
            # A_ecos x = b_ecos  <=>  A x + b = 0 on the zero rows;  h - G x in K  with G = -A, h = b
            z = self._zero
            self._A_eq, RAe = rows_block(0, z, -1.0)
            self._G, RG = rows_block(z, m - z, -1.0)
            Rbe, Rh = vec_block(0, z), vec_block(z, m - z)
            for name, blk in (("Ae", RAe), ("be", Rbe), ("G", RG), ("h", Rh)):
                setattr(self, f"_sl_{name}", slice(off, off + blk.shape[0]))
                off += blk.shape[0]
                blocks.append(blk)
            self._ecos_dims = {"l": self._nonneg, "q": list(self._soc), "e": 0}
            self._G_ind = self._G.indices.astype(np.int64)
            self._G_ptr = self._G.indptr.astype(np.int64)
            self._Ae_ind = self._A_eq.indices.astype(np.int64)
            self._Ae_ptr = self._A_eq.indptr.astype(np.int64)
            self._ecos_opts = {k: v for k, v in self.options.items() if k not in ("warm_start",)}
            self._ecos_opts.setdefault("verbose", False)
            import _ecos

            self._csolve = _ecos.csolve
        else:
            # Clarabel: A_c x + s = b, s in K with A_c = -A.  OSQP: l <= A_o x <= u with A_o = -A.
            self._Acsc, RAall = rows_block(0, m, -1.0)
            Rb = vec_block(0, m)
            for name, blk in (("A", RAall), ("b", Rb)):
                setattr(self, f"_sl_{name}", slice(off, off + blk.shape[0]))
                off += blk.shape[0]
                blocks.append(blk)
            self._solver_obj = None
            if self.solver == "CLARABEL":
                self._build_clarabel_settings()
            elif self.solver == "DAQP":
                self._build_daqp(m, n)
            else:
                self._osqp_settings = {**OSQP_DEFAULTS, **{k: v for k, v in self.options.items()
                                                            if k not in ("warm_start",)}}
                self._osqp_settings.setdefault("verbose", False)
                self._l = np.empty(m)
                self._l[self._zero:] = -np.inf
        self._R = sp.csr_array(sp.vstack(blocks, format="csr"))
        self._R.sort_indices()
        self._sl_d = self._i_d
        self._probe_inverse(chain, inverse_data, pp)

    @staticmethod
    def _csc_pattern(rows, cols, n_rows, n_cols):
        """A CSC matrix (values to be filled) with the given entries, and the order of the entries in it."""
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        order = np.lexsort((rows, cols))
        r, c = rows[order], cols[order]
        if r.size > 1 and np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
            raise _Unsupported("duplicate matrix entries")
        indptr = np.zeros(n_cols + 1, dtype=np.int64)
        np.cumsum(np.bincount(c, minlength=n_cols), out=indptr[1:])
        M = sp.csc_matrix((np.zeros(r.size), r.astype(np.int32), indptr.astype(np.int32)), shape=(n_rows, n_cols))
        return M, order

    def _build_clarabel_settings(self) -> None:
        import clarabel

        self._clarabel = clarabel
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        self._accept_unknown = bool(self.options.get("accept_unknown", False))
        for key, val in self.options.items():
            if key in ("use_quad_obj", "accept_unknown", "warm_start"):
                continue
            try:
                setattr(settings, key, val)
            except (AttributeError, TypeError) as exc:
                raise _Unsupported(f"Clarabel setting {key!r}: {exc}") from exc
        self._clarabel_settings = settings
        cones = []
        if self._zero:
            cones.append(clarabel.ZeroConeT(self._zero))
        if self._nonneg:
            cones.append(clarabel.NonnegativeConeT(self._nonneg))
        cones += [clarabel.SecondOrderConeT(k) for k in self._soc]
        self._clarabel_cones = cones
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

        self._clarabel_status = dict(CLARABEL.STATUS_MAP)
        if self._accept_unknown:
            self._clarabel_status["InsufficientProgress"] = s.OPTIMAL_INACCURATE

    def _probe_inverse(self, chain, inverse_data, pp) -> None:
        """The selection ``x[idx]`` of every variable and the affine map of the objective, checked by probes."""
        from cvxpy.reductions.solution import Solution

        n = pp.x.size
        reductions = list(zip(chain.reductions[:-1], inverse_data[:-1]))

        def invert(x, opt):
            sol = Solution(s.OPTIMAL, opt, {pp.x.id: x}, {}, {})
            for red, inv in reversed(reductions):
                sol = red.invert(sol, inv)
            return sol

        # a probe 1..n shows which solver entry each variable entry is; nonpositive variables are
        # projected onto their domain by the chain (Leaf.project), so they are read from the probe -1..-n
        up = np.arange(1, n + 1, dtype=float)
        sol_up, sol_down = invert(up, 0.0), invert(-up, 0.0)
        self._var_idx = []
        for v in self._variables:
            if getattr(v, "sparse_idx", None) is not None:
                raise _Unsupported("sparse variables")
            idx = None
            for sol, sign in ((sol_up, 1.0), (sol_down, -1.0)):
                val = sol.primal_vars.get(v.id)
                if val is None:
                    raise _Unsupported(f"variable {v.name()} not recovered by the chain")
                val = sign * np.asarray(val, dtype=float).reshape(v.shape)
                cand = np.rint(val).astype(np.int64) - 1
                if np.all(val == cand + 1) and np.all(cand >= 0) and np.all(cand < n):
                    idx = cand
                    break
            if idx is None:
                raise _Unsupported(f"variable {v.name()} is not a selection of the solver's variables")
            self._var_idx.append([v, idx, None])
        # a random probe (both signs) checks the selection and finds the variables the chain projects
        rng = np.random.default_rng(12345)
        probe2 = rng.standard_normal(n)
        sol2 = invert(probe2, 1.0)
        for entry in self._var_idx:
            v, idx, _ = entry
            got = np.asarray(sol2.primal_vars[v.id], dtype=float).reshape(v.shape)
            sel = probe2[idx]
            if np.array_equal(got, sel):
                continue
            if np.array_equal(got, np.maximum(sel, 0.0)):
                entry[2] = "nonneg"
            elif np.array_equal(got, np.minimum(sel, 0.0)):
                entry[2] = "nonpos"
            elif np.array_equal(got, np.asarray(v.project(sel), dtype=float)):
                entry[2] = "project"
            else:
                raise _Unsupported(f"variable {v.name()}: probe check failed")
        sol = sol_up
        v0 = float(sol.opt_val)
        self._obj_scale = float(sol2.opt_val) - v0
        self._obj_shift = v0
        if self._obj_scale not in (1.0, -1.0):
            raise _Unsupported("objective map is not a sign")

    # -------------------------------------------------------------- solve
    def _data(self) -> np.ndarray:
        pvec = self._pvec
        for p, a, b in self._pspec:
            val = p.value
            if val is None:
                raise ValueError(f"parameter {p.name()} has no value")
            pvec[a:b] = val.ravel(order="F") if isinstance(val, np.ndarray) and val.ndim > 1 else np.ravel(val)
        return self._R @ pvec

    def solve(self) -> tuple[str, float]:
        """Solve with the current parameter values; returns ``(status, solver_time_s)`` and never raises."""
        if not self.native:
            from .mpc import solve_problem

            status, t = solve_problem(self.problem, self.solver, self.options)
            self.status, self.solver_time_s = status, t
            val = self.problem.value
            self.objective = float(val) if val is not None else float("nan")
            return status, t
        try:
            v = self._data()
            if self.solver == "ECOS":
                status, x, pcost, t = self._solve_ecos(v)
            elif self.solver == "CLARABEL":
                status, x, pcost, t = self._solve_clarabel(v)
            elif self.solver == "DAQP":
                status, x, pcost, t = self._solve_daqp(v)
            else:
                status, x, pcost, t = self._solve_osqp(v)
        except Exception as exc:  # noqa: BLE001 - a failed solve is a status, never an exception
            self.problem._solver_error = f"{type(exc).__name__}: {exc}"  # kept for debugging only
            return self._finish(s.SOLVER_ERROR, None, float("nan"), float("nan"))
        return self._finish(status, x, pcost + v[self._i_d] if x is not None else float("nan"), t)

    def _finish(self, status, x, opt, t):
        problem = self.problem
        self.solver_time_s = t
        if status in s.SOLUTION_PRESENT and x is not None:
            for var, idx, proj in self._var_idx:
                val = x[idx]
                if proj is not None:  # as the chain does (CvxAttr2Constr: Leaf.project)
                    if proj == "nonneg":
                        np.maximum(val, 0.0, out=val)
                    elif proj == "nonpos":
                        np.minimum(val, 0.0, out=val)
                    else:
                        val = np.asarray(var.project(val), dtype=float)
                var.save_value(val)
            value = self._obj_shift + self._obj_scale * opt
        else:
            for var, _, _ in self._var_idx:
                var.save_value(None)
            if status in (s.INFEASIBLE, s.INFEASIBLE_INACCURATE):
                value = self._obj_scale * math.inf
            elif status in (s.UNBOUNDED, s.UNBOUNDED_INACCURATE):
                value = -self._obj_scale * math.inf
            else:
                value = float("nan")
        problem._status = status
        problem._value = value
        problem._solver_stats = SolverStats(
            self.solver, solve_time=t, setup_time=self.info.get("setup_time"), num_iters=self.info.get("iterations"))
        if status in s.ERROR:
            status = "solver_error"
        elif status == s.OPTIMAL_INACCURATE:
            from .mpc import INACCURATE_TOL, _max_residual

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                if _max_residual(problem) > INACCURATE_TOL:
                    status = "inaccurate_rejected"
        self.status = str(status)
        self.objective = float(value)
        return self.status, float(t)

    # ----- ECOS
    def _solve_ecos(self, v):
        m_G = self._G.shape[0]
        z = self._zero
        c = v[self._sl_q]
        args = [(m_G, self.n_vars, z), c, v[self._sl_G], self._G_ind, self._G_ptr, v[self._sl_h], self._ecos_dims]
        if z:
            args += [v[self._sl_Ae], self._Ae_ind, self._Ae_ptr, v[self._sl_be]]
        sol = self._csolve(*args, **self._ecos_opts)
        info = sol["info"]
        timing = info["timing"]
        self.info = {"setup_time": timing["tsetup"], "solve_time": timing["tsolve"], "iterations": info["iter"]}
        status = _ECOS_STATUS.get(info["exitFlag"], s.SOLVER_ERROR)
        x = np.asarray(sol["x"]) if status in s.SOLUTION_PRESENT else None
        return status, x, float(info["pcost"]), float(timing["tsetup"] + timing["tsolve"])

    # ----- Clarabel
    def _solve_clarabel(self, v):
        q, b = v[self._sl_q], v[self._sl_b]
        Pd, Ad = v[self._sl_P], v[self._sl_A]
        solver = self._solver_obj
        reused = solver is not None and self.reuse_solver
        if reused:
            kw = {"q": q, "b": b}  # P and A only when their values moved (Clarabel re-checks what it is given)
            if not np.array_equal(Pd, self._clarabel_last[0]):
                kw["P"] = Pd
            if not np.array_equal(Ad, self._clarabel_last[1]):
                kw["A"] = Ad
            solver.update(**kw)
            self._clarabel_last = (Pd, Ad)
        else:
            self._P.data = Pd
            self._Acsc.data = Ad
            solver = self._clarabel.DefaultSolver(self._P, q, self._Acsc, b, self._clarabel_cones,
                                                  self._clarabel_settings)
        res = solver.solve()
        t = float(res.solve_time)
        if reused:
            # Clarabel's solve_time adds the setup of the solver's construction to every later
            # solve (its setup timer is never reset); this solve did no such setup
            t = max(t - self._clarabel_setup0, 0.0)
        elif self.reuse_solver:
            setup0 = _clarabel_setup_time(solver)
            if (setup0 is not None and hasattr(solver, "update")
                    and getattr(solver, "is_data_update_allowed", lambda: False)()):
                self._solver_obj, self._clarabel_setup0 = solver, setup0
                self._clarabel_last = (Pd, Ad)
            else:
                self.reuse_solver = False
        status = self._clarabel_status.get(str(res.status), s.SOLVER_ERROR)
        self.info = {"setup_time": None if reused else getattr(self, "_clarabel_setup0", None),
                     "solve_time": t, "iterations": int(res.iterations), "reused": reused}
        x = np.asarray(res.x) if status in s.SOLUTION_PRESENT else None
        return status, x, float(res.obj_val), t

    # ----- DAQP
    def _build_daqp(self, m: int, n: int) -> None:
        """Dense layout for DAQP: where each matrix value goes in ``H`` (both triangles) and ``A``."""
        import daqp

        self._daqp = daqp
        P, A = self._P, self._Acsc
        self._P_rc = (P.indices.astype(np.int64), np.repeat(np.arange(n), np.diff(P.indptr)))
        self._A_rc = (A.indices.astype(np.int64), np.repeat(np.arange(n), np.diff(A.indptr)))
        # simple bounds first (DAQP reads the first len(bupper) - rows(A) entries as bounds on x)
        lb, ub = self._var_bounds
        lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, dtype=float).ravel()
        ub = np.full(n, np.inf) if ub is None else np.asarray(ub, dtype=float).ravel()
        if lb.shape != (n,) or ub.shape != (n,):
            raise _Unsupported("variable bounds of unexpected shape")
        self._daqp_nb = n
        self._daqp_upper = np.concatenate([ub, np.zeros(m)])
        self._daqp_lower = np.concatenate([lb, np.full(m, -np.inf)])
        self._daqp_sense = np.zeros(n + m, dtype=np.intc)
        self._daqp_sense[n:n + self._zero] = 5                 # equality rows
        self._daqp_opts = {k: v for k, v in self.options.items() if k not in ("warm_start",)}

    def _solve_daqp(self, v):
        """DAQP (dense dual active set): ``min 1/2 x'Hx + f'x  s.t.  blower <= A x <= bupper``.

        ``H`` is filled from the upper-triangle values of ``P`` (both
        triangles), ``A = -A_cone`` with ``bupper = b`` and ``blower = b`` on the
        equality rows (``sense = 5``), ``-inf`` elsewhere; the constant variable
        bounds CVXPY hands DAQP (``nonneg`` variables) come first, as simple bounds. Singular ``H`` (the
        auxiliary and slack variables carry no quadratic cost) are left to
        DAQP's automatic proximal regularisation (its default ``eps_prox < 0``).
        The time is DAQP's ``setup_time + solve_time``.
        """
        n, m = self.n_vars, self.n_constraints
        q, b = v[self._sl_q], v[self._sl_b]
        # dense arrays kept between solves: every structural nonzero is rewritten, the rest stays 0
        # (DAQP does not modify its inputs)
        if getattr(self, "_daqp_H", None) is None:
            self._daqp_H, self._daqp_A = np.zeros((n, n)), np.zeros((m, n))
        H, A = self._daqp_H, self._daqp_A
        r, c = self._P_rc
        Pd = v[self._sl_P]
        H[r, c] = Pd
        H[c, r] = Pd
        A[self._A_rc] = v[self._sl_A]
        nb = self._daqp_nb
        upper = self._daqp_upper.copy()
        upper[nb:] = b
        lower = self._daqp_lower.copy()
        lower[nb:nb + self._zero] = b[: self._zero]
        x, _, flag, info = self._daqp.solve(H, np.ascontiguousarray(q), A, upper, lower,
                                               self._daqp_sense, **self._daqp_opts)
        status = _DAQP_STATUS.get(int(flag), s.SOLVER_ERROR)
        t = float(info["setup_time"]) + float(info["solve_time"])
        self.info = {"setup_time": float(info["setup_time"]), "solve_time": float(info["solve_time"]),
                     "iterations": int(info["iterations"])}
        x = np.array(x, dtype=float) if status in s.SOLUTION_PRESENT else None
        # the objective from x: DAQP's fval is that of its proximal subproblem when it regularises
        obj = float(0.5 * x @ (H @ x) + q @ x) if x is not None else float("nan")
        return status, x, obj, t

    # ----- OSQP
    def set_warm_start(self, values: dict | None = None, x: np.ndarray | None = None, y: np.ndarray | None = None):
        """Start the next OSQP solve from given variable values (the rest: the last solution).

        ``values`` maps CVXPY ``Variable`` s of the problem to arrays of their
        shape (e.g. the previous plan shifted by one step); ``x`` / ``y`` are
        whole solver-space vectors. Only affects OSQP (interior-point solvers
        do not warm start).
        """
        if not self.native or self.solver != "OSQP":
            return
        if x is not None:
            self._ws_x = np.array(x, dtype=float)
        if y is not None:
            self._ws_y = np.array(y, dtype=float)
        if values:
            if self._ws_x is None:
                self._ws_x = np.zeros(self.n_vars)
            where = {id(var): idx for var, idx, _ in self._var_idx}
            for var, val in values.items():
                idx = where.get(id(var))
                if idx is not None:
                    self._ws_x[idx] = np.asarray(val, dtype=float).reshape(var.shape)

    def last_solution_vector(self):
        """The solver-space primal and dual vectors of the last OSQP solve (``None`` before one)."""
        return getattr(self, "_last_x", None), getattr(self, "_last_y", None)

    def _solve_osqp(self, v):
        import osqp

        q, b = v[self._sl_q], v[self._sl_b]
        Pd, Ad = v[self._sl_P], v[self._sl_A]
        l = self._l
        l[: self._zero] = b[: self._zero]
        solver = self._solver_obj
        if solver is None:
            self._P.data = Pd.copy()
            self._Acsc.data = Ad.copy()
            solver = osqp.OSQP()
            solver.setup(P=self._P, q=q, A=self._Acsc, l=l.copy(), u=b, **self._osqp_settings)
            self._solver_obj = solver
            self._Pd_last = Pd.copy()
        else:
            if np.array_equal(Pd, self._Pd_last):
                solver.update(q=q, l=l, u=b, Ax=Ad)
            else:
                solver.update(q=q, l=l, u=b, Px=Pd, Ax=Ad)
                self._Pd_last = Pd.copy()
        if self.warm_start and (self._ws_x is not None or self._ws_y is not None):
            kw = {}
            if self._ws_x is not None:
                kw["x"] = self._ws_x
            if self._ws_y is not None:
                kw["y"] = self._ws_y
            solver.warm_start(**kw)
        elif not self.warm_start:
            solver.warm_start(x=np.zeros(self.n_vars), y=np.zeros(self.n_constraints))
        try:
            res = solver.solve(raise_error=False)
        except TypeError:  # an OSQP without the keyword
            res = solver.solve()
        inf = res.info
        status = _OSQP_STATUS.get(int(inf.status_val), s.SOLVER_ERROR)
        self.info = {"setup_time": float(inf.setup_time), "solve_time": float(inf.solve_time),
                     "update_time": float(inf.update_time), "polish_time": float(inf.polish_time),
                     "iterations": int(inf.iter)}
        x = np.array(res.x) if status in s.SOLUTION_PRESENT else None
        if x is not None and status == s.OPTIMAL:
            self._last_x, self._last_y = x.copy(), np.array(res.y)
            self._ws_x, self._ws_y = self._last_x.copy(), self._last_y.copy()
        else:
            self._ws_x = self._ws_y = None
        return status, x, float(inf.obj_val) if x is not None else float("nan"), float(inf.run_time)

    # ------------------------------------------------------------ helpers
    @property
    def value(self) -> float:
        """Alias of :attr:`objective`."""
        return self.objective

    def variable_index(self, var: cp.Variable) -> np.ndarray:
        """Positions of ``var`` 's entries in the solver's primal vector (native path only)."""
        for v, idx, _ in self._var_idx:
            if v is var:
                return idx
        raise KeyError(var.name())

    def __repr__(self) -> str:
        mode = "native" if self.native else f"via solve_problem ({self.fallback_reason})"
        return f"FastProblem({self.solver}, {self.n_vars} vars, {self.n_constraints} rows, {mode})"


_CHEAP_ATTRIBUTES = ("nonneg", "nonpos")


def assign(param: cp.Parameter, value) -> None:
    """``param.value = value`` with the checks that matter, about 10x cheaper.

    CVXPY's setter converts the value, projects it onto the parameter's
    domain and compares with ``allclose`` (60-80 us for any parameter, with
    or without attributes). Here: a float copy, the shape check, the sign
    check for ``nonneg`` / ``nonpos``; a parameter with any other attribute
    (``pos``, ``PSD``, ``symmetric``, ``boolean``, bounds, sparsity, ...) goes
    through the CVXPY setter. Raises ``ValueError`` as the setter does.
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


def timed_solve(fast: FastProblem) -> tuple[str, float, float]:
    """``(status, solver_time_s, wall_time_s)`` of one :meth:`FastProblem.solve` (for benchmarks)."""
    t0 = time.perf_counter()
    status, t = fast.solve()
    return status, t, time.perf_counter() - t0
