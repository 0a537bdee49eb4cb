"""The numeric problem layer (controllers/solvers.py and each formulation's condensed data) against CVXPY.

CVXPY is the oracle. Recorded states: each controller runs in closed loop on
Duffing (the numeric path, its default) and after every step, with the
step's data still in the ``Parameter`` s of its CVXPY reference problems
(:meth:`KoopmanMPC.reference_problem`), every layer is solved both ways: the
condensed numeric data (``layer_data`` / ``qp_data``) by the numeric solver
and the CVXPY problem by ``problem.solve``. Statuses must match (solved or
not) and the plans agree.

Tolerances. A QP layer's CVXPY reference is solved by DAQP too (through
CVXPY, ``eta_prox = 1e-10``): an active-set method ends on the exact optimum
of its active set, so the plans must agree to ``1e-5 (1 + max |u|)``
(measured: 1e-9..1e-7 for ``rkmpc``'s and the nominal layers, up to 3e-6 for
``rkmpc-qp``'s: CVXPY's form leaves the inputs without a quadratic term,
``||F u||^2`` through auxiliaries, and the distances and slacks have none on
either side, which DAQP regularises by proximal iterations; where DAQP fails
on CVXPY's form, Clarabel is the reference). A second-order-cone layer's reference is Clarabel, an interior
point method: its stopping rule bounds the duality gap (``<= 1e-8 max(1,
|v|)``), and the plan only through the strong convexity of the condensed
cost in the inputs (``H >= 2 R``): ``||du||_2 <= sqrt(2 (gap_1 + gap_2) /
lambda_min(H))``, which is the tolerance used there (and for ECOS, which takes
the quadratic cost as an epigraph cone: measured up to 1e-4, where DAQP and
Clarabel agree to 1e-7). OSQP (ADMM to ``eps = 1e-5``, polished) is held to
``1e-3``. Objectives agree to ``1e-6`` relative. No timing is asserted.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from rkmpc_bench import load_config, make_env
from rkmpc_bench.controllers.mpc import assign, solve_problem
from rkmpc_bench.controllers.solvers import ConeData, QPData, SolverSettings, make_solver
from rkmpc_bench.data import collect

SOLVED = ("optimal", "optimal_inaccurate")


@pytest.fixture(scope="module")
def duffing():
    exp = load_config("duffing_paper")
    env = make_env(exp)
    data = {}
    for sc in exp.scenarios:
        data[sc.name] = (sc, collect(env, exp.data.trajectories, exp.data.steps, 0,
                                     reset_options=sc.reset_options(), action_scale=exp.data.action_scale))
    yield exp, env, data
    env.close()


def _run(duffing, make, scenario, steps, check):
    """Closed loop of ``make()`` on a scenario; ``check(controller)`` after every step (the step's data set)."""
    exp, env, data = duffing
    sc, ds = data[scenario]
    c = make()
    c.fit(ds)
    obs, _ = env.reset(seed=0, options=sc.reset_options())
    c.reset(np.asarray(obs, dtype=float), env.unwrapped.task)
    x = np.asarray(obs, dtype=float)
    for _ in range(steps):
        u = c.act(x)
        check(c)
        x, *_ = env.step(np.asarray(u, dtype=np.float32))
        x = np.asarray(x, dtype=float)
    return c


DAQP_REF = {"eta_prox": 1e-10}


def _gap_tol(data, v, nu):
    """The plan tolerance of an interior-point answer (module docstring): the gap bound over ``H``'s least eigenvalue."""
    H = data.H if isinstance(data, QPData) else data.P
    lam = float(np.linalg.eigvalsh(H[:nu, :nu])[0])
    return float(np.sqrt(2.0 * 2e-8 * max(1.0, abs(v)) / lam))


def _same(status_num, status_ref, seen, U_num=None, U_ref=None, v_num=None, v_ref=None, tol=None):
    solved_num, solved_ref = status_num in SOLVED, status_ref in SOLVED
    assert solved_num == solved_ref, (status_num, status_ref)
    seen.append(status_ref)
    if solved_ref:
        tol = 1e-5 * (1.0 + float(np.max(np.abs(U_ref)))) if tol is None else tol
        assert float(np.max(np.abs(U_num - U_ref))) <= tol
        assert v_num == pytest.approx(v_ref, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("solver", ["ECOS", "CLARABEL", "DAQP", "OSQP"])
def test_nominal_qp_matches_cvxpy(duffing, solver):
    from rkmpc_bench.controllers.nominal import NominalKoopmanMPC

    seen = []
    solvers = {}

    def check(c):
        pb = c.problem_
        data = c.qp_data(pb.psi0.value)
        res = solvers.setdefault(solver, make_solver(SolverSettings(solver))).solve(data)
        st, _ = solve_problem(pb.problem, "DAQP", DAQP_REF)
        U_ref = None if pb.U.value is None else np.array(pb.U.value)
        U_num = None if res.x is None else res.x.reshape(U_ref.shape if U_ref is not None else (1, -1), order="F")
        if solver == "OSQP" and res.status in SOLVED:   # ADMM to eps 1e-5 (polished): compare to its tolerance
            assert st in SOLVED
            assert float(np.max(np.abs(U_num - U_ref))) <= 1e-3
            seen.append(st)
            return
        tol = (_gap_tol(data, pb.problem.value, data.n) if solver in ("ECOS", "CLARABEL") and st in SOLVED
               else 1e-6 * (1.0 + float(np.max(np.abs(U_ref)))) if st in SOLVED else None)
        _same(res.status, st, seen, U_num, U_ref, res.objective, pb.problem.value, tol)

    _run(duffing, lambda: NominalKoopmanMPC(ridge=0.0, history="zeros", solver="ECOS", Q=[1.0, 1.0], R=0.01),
         "case2", 25, check)
    assert "optimal" in seen
    if solver != "OSQP":
        assert "infeasible" in seen   # case 2 drives the nominal model into infeasible states: both say so


def _layers_check(seen, solver=None):
    def check(c):
        for layer, lp in c.layers_.items():
            data, layout = c.layer_data(layer)
            name = solver or c._layer_settings(isinstance(data, QPData)).name
            opts = c.qp_solver.options if name == "DAQP" and c.qp_solver is not None else {}
            res = make_solver(SolverSettings(name, opts)).solve(data)
            qp = isinstance(data, QPData)
            st, _ = solve_problem(lp.problem, "DAQP" if qp else "CLARABEL", DAQP_REF if qp else {})
            if st == "solver_error" and qp:    # DAQP on CVXPY's form failed (it happens with rkmpc-qp's l1 rows)
                qp = False
                st, _ = solve_problem(lp.problem, "CLARABEL", {})
            if res.status in SOLVED:
                a, b = layout["u"]
                U_num = res.x[a:b].reshape(lp.U.shape, order="F")
            else:
                U_num = None
            tol = (_gap_tol(data, lp.problem.value, lp.U.size) if (name == "ECOS" or not qp) and st in SOLVED
                   else 1e-5 * (1.0 + float(np.max(np.abs(lp.U.value)))) if st in SOLVED else None)
            _same(res.status, st, seen.setdefault(layer, []), U_num,
                  None if lp.U.value is None else np.array(lp.U.value), res.objective, lp.problem.value, tol)
    return check


def _rkmpc(**kw):
    from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC

    return RobustKoopmanMPC(d_x=3, d_u=3, horizon=10, Q=[1.0, 1.0], R=0.01,
                            fallback_layers=("tube-prefix", "soft-tube", "elastic-tube", "nominal", "soft"), **kw)


@pytest.mark.parametrize("tube", ["conformal", "lipschitz"])
@pytest.mark.parametrize("scenario", ["case1", "case2"])
def test_rkmpc_every_layer_matches_cvxpy(duffing, tube, scenario):
    seen = {}
    c = _run(duffing, lambda: _rkmpc(tube=tube), scenario, 12, _layers_check(seen))
    assert set(seen) == {"", "tube-prefix", "soft-tube", "elastic-tube", "nominal", "soft"}
    assert "optimal" in seen[""] + seen["nominal"]
    if tube == "lipschitz":
        data, _ = c.layer_data("")
        assert isinstance(data, ConeData) and any(kind == "soc" for kind, _ in data.cones)


def test_rkmpc_response_shape_and_ecos(duffing):
    seen = {}
    _run(duffing, lambda: _rkmpc(conformal_shape="response"), "case1", 6, _layers_check(seen, solver="ECOS"))
    assert "optimal" in seen[""]


def test_rkmpc_terminal_ellipsoid_layers_match_cvxpy(duffing):
    seen = {}
    c = _run(duffing, lambda: _rkmpc(tube="lipschitz", terminal="ellipsoid", ridge="auto"), "case1", 6,
             _layers_check(seen))
    if not c.terminal_feasible_:
        pytest.skip("no robust-invariant ellipsoid for this model")
    assert "sig_T" in c.layer_data("nominal")[1] or "sig_T" in c.layer_data("soft-tube")[1]


@pytest.mark.parametrize("norm", ["linf", "l1"])
def test_rkmpc_qp_layers_match_cvxpy(duffing, norm):
    from rkmpc_bench.controllers.rkmpc_qp import QPRobustKoopmanMPC

    seen = {}
    _run(duffing, lambda: QPRobustKoopmanMPC(d_x=3, d_u=3, horizon=10, Q=[1.0, 1.0], R=0.01, norm=norm,
                                             solver="DAQP", fallback_layers=("soft-tube", "nominal", "soft")),
         "case1", 10, _layers_check(seen))
    assert "optimal" in seen[""]


@pytest.mark.parametrize("label", ["rkmpc", "rkmpc-lipschitz", "nominal-kmpc"])
def test_closed_loop_numeric_equals_cvxpy(duffing, label):
    """The whole closed loop, numeric against the CVXPY formulation: the same inputs and statuses, step by step."""
    exp, env, data = duffing
    spec = next(s for s in exp.controllers if s.label == label)
    runs = []
    for formulation in ("numeric", "cvxpy"):
        from dataclasses import replace

        sp = replace(spec, params={**spec.params, "formulation": formulation})
        out = []
        _run(duffing, sp.make, "case2", 20, lambda c: out.append((c.last_stats.status, c.last_stats.fallback)))
        runs.append(out)
    assert runs[0] == runs[1]


def test_formulation_is_validated():
    from rkmpc_bench.controllers.nominal import NominalKoopmanMPC
    from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC
    from rkmpc_bench.controllers.rkmpc_paper import PaperRobustKoopmanMPC

    with pytest.raises(ValueError, match=r"formulation: expected one of \['numeric', 'cvxpy'\], got 'dense'"):
        NominalKoopmanMPC(formulation="dense")
    with pytest.raises(ValueError, match="formulation"):
        RobustKoopmanMPC(formulation="dense")
    with pytest.raises(ValueError, match="formulation"):
        PaperRobustKoopmanMPC(formulation="numeric")   # the paper's reference path is CVXPY only
    with pytest.raises(ValueError, match="solver: 'SCS' has no numeric path"):
        NominalKoopmanMPC(solver="SCS")
    NominalKoopmanMPC(solver="SCS", formulation="cvxpy")


def test_assign_matches_the_cvxpy_setter():
    p = cp.Parameter((2, 3), nonneg=True)
    v = np.arange(6.0).reshape(2, 3)
    assign(p, v)
    np.testing.assert_array_equal(p.value, v)
    v[0, 0] = 99.0
    assert p.value[0, 0] == 0.0  # a copy
    with pytest.raises(ValueError):
        assign(p, -v)
    with pytest.raises(ValueError):
        assign(p, np.ones(6))
    q = cp.Parameter(nonpos=True)
    assign(q, -2.0)
    assert q.value == -2.0
    with pytest.raises(ValueError):
        assign(q, 1.0)
    s = cp.Parameter((2, 2), PSD=True)  # other attributes: the CVXPY setter
    assign(s, np.eye(2))
    with pytest.raises(ValueError):
        assign(s, -np.eye(2))
