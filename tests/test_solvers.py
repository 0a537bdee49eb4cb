"""The solver protocol of the numeric layer (controllers/solvers.py) on small problems, against CVXPY.

Random strongly convex QPs (equalities, inequalities, simple bounds) and
SOCPs, solved by each solver through its own API and by CVXPY + Clarabel.
Tolerances: Clarabel, DAQP and ECOS to ``2e-5`` in ``x`` (Clarabel's and
ECOS's gap tolerance is 1e-8 and the problems' Hessians have eigenvalues
``>= 0.1``, so ``||dx|| <= sqrt(2 * 1e-8 * |v| / 0.1)`` is below that here),
OSQP to ``1e-4`` (ADMM to ``eps = 1e-5``, polished); objectives to ``1e-6``
relative. No timing is asserted.
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from rkmpc_bench.controllers.solvers import (ConeData, QPData, SolverSettings, make_solver, max_residual,
                                             qp_to_cone)


def _random_qp(rng, n=6, m=9, eq=2):
    M = rng.normal(size=(n, n))
    A = rng.normal(size=(m, n))
    u = rng.uniform(0.1, 1.0, m)
    l = np.full(m, -np.inf)
    l[:eq] = u[:eq] = 0.1 * rng.normal(size=eq)
    return QPData(M @ M.T + 0.1 * np.eye(n), rng.normal(size=n), A, l, u, np.full(n, -2.0), np.full(n, 2.0), 1.5)


def _cvxpy_qp(qp):
    x = cp.Variable(qp.n)
    eq = np.isfinite(qp.l) & (qp.l == qp.u)
    cons = [qp.A[eq] @ x == qp.u[eq], qp.A[~eq] @ x <= qp.u[~eq], x >= qp.lb, x <= qp.ub]
    pr = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, qp.H) + qp.f @ x + qp.c0), cons)
    pr.solve(solver="CLARABEL")
    return x.value, pr.value


@pytest.mark.parametrize("solver", ["DAQP", "OSQP", "CLARABEL", "ECOS"])
def test_solvers_match_cvxpy_on_random_qps(solver):
    rng = np.random.default_rng(3)
    s = make_solver(SolverSettings(solver))
    for _ in range(4):                 # one solver object: OSQP is updated in place from the second on
        qp = _random_qp(rng)
        x_ref, v_ref = _cvxpy_qp(qp)
        res = s.solve(qp)
        assert res.status == "optimal"
        np.testing.assert_allclose(res.x, x_ref, atol=1e-4 if solver == "OSQP" else 2e-5)
        assert res.objective == pytest.approx(v_ref, rel=1e-6, abs=1e-6)
        assert res.solver_time_s > 0


@pytest.mark.parametrize("solver", ["CLARABEL", "ECOS"])
@pytest.mark.parametrize("reuse", [False, True])
def test_socp_matches_cvxpy(solver, reuse):
    rng = np.random.default_rng(4)
    n = 5
    s = make_solver(SolverSettings(solver, reuse=reuse))
    for _ in range(3):
        M = rng.normal(size=(n, n))
        H, f = M @ M.T + np.eye(n), rng.normal(size=n)
        x = cp.Variable(n)
        pr = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, H) + f @ x), [cp.norm(x[1:]) <= 0.5 + x[0]])
        pr.solve(solver="CLARABEL")
        b = np.zeros(n)
        b[0] = 0.5
        res = s.solve(ConeData(H, f, -np.eye(n), b, [("soc", n)]))
        assert res.status == "optimal"
        np.testing.assert_allclose(res.x, x.value, atol=1e-4)
        assert res.objective == pytest.approx(pr.value, rel=1e-6, abs=1e-6)
    if solver == "CLARABEL":
        assert res.info["time_includes_first_setup"] == reuse


@pytest.mark.parametrize("solver", ["DAQP", "OSQP", "CLARABEL", "ECOS"])
def test_infeasible_and_never_raises(solver):
    qp = QPData(np.eye(2), np.zeros(2), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.full(2, -np.inf), np.array([-1.0, -1.0]))
    res = make_solver(SolverSettings(solver)).solve(qp)
    assert res.status == "infeasible" and res.x is None and res.objective == np.inf
    bad = QPData(np.eye(2), np.zeros(3), np.eye(2), np.zeros(2), np.zeros(2))   # inconsistent shapes
    res = make_solver(SolverSettings(solver)).solve(bad)
    assert res.status == "solver_error" and res.x is None and "error" in res.info


def test_iteration_limits_and_options():
    rng = np.random.default_rng(5)
    qp = _random_qp(rng, n=20, m=40, eq=0)
    assert make_solver(SolverSettings("OSQP", {"max_iter": 1, "polishing": False})).solve(qp).status in (
        "user_limit", "optimal_inaccurate", "inaccurate_rejected")
    assert make_solver(SolverSettings("CLARABEL", {"max_iter": 1})).solve(qp).status in (
        "user_limit", "optimal_inaccurate", "inaccurate_rejected")
    assert make_solver(SolverSettings("ECOS", {"max_iters": 1})).solve(qp).status in (
        "user_limit", "optimal_inaccurate", "inaccurate_rejected")
    with pytest.raises(ValueError, match="solver: expected one of"):
        make_solver(SolverSettings("SCS"))
    with pytest.raises(ValueError, match="no setting 'nope'"):
        make_solver(SolverSettings("CLARABEL", {"nope": 1}))


def test_osqp_warm_start_and_residual():
    rng = np.random.default_rng(6)
    qp = _random_qp(rng)
    s = make_solver(SolverSettings("OSQP"))
    first = s.solve(qp)
    assert s.shape == (qp.n, qp.A.shape[0] + qp.n)     # the simple bounds as rows
    s.warm_start(x=first.x)                             # from the solution itself: converged at once
    again = s.solve(qp)
    assert again.info["iterations"] <= first.info["iterations"]
    np.testing.assert_allclose(again.x, first.x, atol=1e-6)
    assert max_residual(qp, first.x) < 1e-5 and max_residual(qp, first.x + 10.0) > 0.1
    cone = qp_to_cone(qp)
    assert max_residual(cone, first.x) < 1e-5


def test_ecos_reuses_its_matrices_only_while_they_are_unchanged():
    """One ECOSSolver over a sequence of QPs (same A, new b; new A; new H) gives a fresh solver's answers bitwise."""
    from dataclasses import replace

    rng = np.random.default_rng(7)
    base = _random_qp(rng)
    seq = [base, replace(base, u=base.u + 0.05, f=base.f[::-1].copy()),       # only the vectors move
           replace(base, A=base.A + 0.1 * rng.normal(size=base.A.shape)),       # a new constraint matrix
           replace(base, H=base.H + np.eye(base.n)), base]                       # a new Hessian, then back
    kept = make_solver(SolverSettings("ECOS"))
    for qp in seq:
        a, b = kept.solve(qp), make_solver(SolverSettings("ECOS")).solve(qp)
        assert a.status == b.status == "optimal"
        assert np.array_equal(a.x, b.x) and a.objective == b.objective
        x_ref, v_ref = _cvxpy_qp(qp)
        assert np.allclose(a.x, x_ref, atol=2e-5)


def _singular_qp(rng, n_u=6, n_s=3, m=14):
    """A QP shaped like the calibrated tube's robust layer: a quadratic cost on ``u``, none on ``s >= 0``."""
    M = rng.normal(size=(n_u, n_u))
    H = np.zeros((n_u + n_s, n_u + n_s))
    H[:n_u, :n_u] = M @ M.T + 0.1 * np.eye(n_u)
    A = rng.normal(size=(m, n_u + n_s))
    u = rng.uniform(0.1, 1.0, m)
    lb = np.concatenate([np.full(n_u, -2.0), np.zeros(n_s)])
    return QPData(H, np.concatenate([rng.normal(size=n_u), 0.01 * np.ones(n_s)]), A, np.full(m, -np.inf), u,
                  lb, np.full(n_u + n_s, 5.0))


@pytest.mark.parametrize("make", [_random_qp, _singular_qp])
def test_daqp_prepared_model_serves_the_next_solve_as_a_fresh_solve(make):
    """``prepare`` sets a model up with a problem's matrices (placeholder vectors); the next solve with the same
    matrices passes only its gradient and bounds and gives a fresh ``daqp.solve``'s answer. A prepared model serves
    one solve, and other matrices are solved afresh."""
    from dataclasses import replace

    rng = np.random.default_rng(8)
    opts = {"eta_prox": 1e-10}
    qp = make(rng)
    step = replace(qp, f=qp.f + 0.3 * rng.normal(size=qp.n), u=qp.u + 0.2 * ~np.isfinite(qp.l))   # same equalities
    s = make_solver(SolverSettings("DAQP", opts))
    assert not s.keeps_state
    s.prepare(qp)
    assert s.prepare_time_s > 0
    a, b = s.solve(step), make_solver(SolverSettings("DAQP", opts)).solve(step)
    assert a.info["path"] == "prepared" and b.info["path"] == "solve"
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    assert s.solve(step).info["path"] == "solve"                         # one solve per prepare
    s.prepare(qp)
    other = replace(step, A=step.A + 0.1)
    res = s.solve(other)
    assert res.info["path"] == "solve" and np.allclose(res.x, _cvxpy_qp(other)[0], atol=2e-5)


def test_daqp_reuse_updates_one_model_in_place_and_warm_starts():
    """With ``reuse`` one model follows a sequence of problems (new vectors, new matrices, a new size) and gives
    CVXPY's answers; with ``warm_start`` a re-solve from the last working set needs no more iterations."""
    from dataclasses import replace

    rng = np.random.default_rng(9)
    base = _random_qp(rng)
    ineq = ~np.isfinite(base.l)
    seq = [base, replace(base, u=base.u + 0.05 * ineq, f=base.f[::-1].copy()),        # the same equality rows
           replace(base, A=base.A + 0.1 * rng.normal(size=base.A.shape)),
           replace(base, H=base.H + np.eye(base.n)), _random_qp(rng, n=4, m=5, eq=1)]
    paths = []
    for warm in (True, False):
        s = make_solver(SolverSettings("DAQP", reuse=True, warm_start=warm))
        assert s.keeps_state
        for qp in seq:
            res = s.solve(qp)
            paths.append(res.info["path"])
            assert res.status == "optimal"
            np.testing.assert_allclose(res.x, _cvxpy_qp(qp)[0], atol=2e-5)
    assert paths[:5] == ["setup", "kept", "updated", "updated", "setup"]
    s = make_solver(SolverSettings("DAQP", reuse=True))
    cold = s.solve(base).info["iterations"]
    assert s.solve(replace(base, f=base.f + 1e-6)).info["iterations"] <= cold


def test_settings_parse_names_the_field():
    """A controller's ``solver`` / ``qp_solver``: a name, a mapping or the settings object; bad input names the field."""
    assert SolverSettings.parse("clarabel") == SolverSettings("CLARABEL")
    kept = SolverSettings("OSQP", {"max_iter": 7}, warm_start=False)
    assert SolverSettings.parse(kept) is kept
    assert SolverSettings.parse({"name": "osqp", "options": {"max_iter": 7}, "warm_start": False}) == kept
    assert SolverSettings.parse({"options": {"iter_limit": 9}}, "qp_solver", default="DAQP") == SolverSettings(
        "DAQP", {"iter_limit": 9})
    assert SolverSettings("DAQP", {"eta_prox": 1.0}).with_default_options({"eta_prox": 2.0, "eps_prox": 0.0}) == \
        SolverSettings("DAQP", {"eta_prox": 1.0, "eps_prox": 0.0})
    for bad, match in ((3, "qp_solver: expected a solver name or a mapping"),
                       ({"nme": "DAQP"}, "qp_solver: unknown key 'nme'"),
                       ({"name": "DAQP", "options": [1]}, r"qp_solver.options: expected a mapping"),
                       ({"name": "DAQP", "reuse": "yes"}, r"qp_solver.reuse: expected true or false"),
                       ({"name": ""}, "qp_solver: expected a solver name"),
                       ({"options": {}}, r"qp_solver: the mapping names no solver")):
        with pytest.raises(ValueError, match=match):
            SolverSettings.parse(bad, "qp_solver")
