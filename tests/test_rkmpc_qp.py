"""rkmpc-qp: the norm bounds, conservativeness against the SOCP, and a closed loop."""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from rkmpc_bench import load_config
from rkmpc_bench.controllers.mpc import cvxpy_solve_args, solve_problem
from rkmpc_bench.controllers.registry import make_controller
from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC
from rkmpc_bench.controllers.distance import norm_factor
from rkmpc_bench.controllers.rkmpc_qp import QPRobustKoopmanMPC
from rkmpc_bench.data import collect
from rkmpc_bench import make_env

SOLVED = ("optimal", "optimal_inaccurate")
QP_PATH = "rkmpc_bench.controllers.rkmpc_qp:QPRobustKoopmanMPC"
DEFAULTS = dict(d_x=3, d_u=3, horizon=10, Q=[1.0, 1.0], R=0.01)


# ---------------------------------------------------------------------------- the bound
@pytest.mark.parametrize("k", [1, 2, 5, 12, 40])
def test_norm_bounds_on_samples(k):
    rng = np.random.default_rng(k)
    D = np.vstack([rng.normal(size=(2000, k)), rng.standard_cauchy(size=(200, k)),
                   np.eye(k), np.ones((1, k)), rng.normal(size=(50, k)) * (rng.random((50, k)) < 0.2)])
    l2 = np.linalg.norm(D, axis=1)
    assert np.all(l2 <= norm_factor("l1", k) * np.abs(D).sum(axis=1) * (1 + 1e-12))
    assert np.all(l2 <= norm_factor("linf", k) * np.abs(D).max(axis=1) * (1 + 1e-12))


def test_norm_bounds_are_tight():
    k = 7
    e1, ones = np.eye(k)[0], np.ones(k)
    assert np.linalg.norm(e1) == pytest.approx(np.abs(e1).sum())                   # l1 tight at e_1
    assert np.linalg.norm(ones) == pytest.approx(np.sqrt(k) * np.abs(ones).max())   # linf factor tight at 1
    assert np.linalg.norm(ones) > np.abs(ones).max()  # without sqrt(k) the inf-norm is no bound
    assert norm_factor("l1", k) == 1.0 and norm_factor("linf", k) == pytest.approx(np.sqrt(k))
    with pytest.raises(ValueError):
        norm_factor("l2", k)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="norm"):
        QPRobustKoopmanMPC(norm="l2")
    with pytest.raises(ValueError, match="warm_start"):
        QPRobustKoopmanMPC(warm_start="sometimes")
    c = make_controller(QP_PATH, {"norm": "linf", "lipschitz": "scaled"})
    assert c.name == "rkmpc-qp" and c.norm == "linf" and c.solver.name == "OSQP" and c.lipschitz == "scaled"
    assert QPRobustKoopmanMPC().solver.options == {"max_iter": 500} and QPRobustKoopmanMPC().norm == "linf"
    assert QPRobustKoopmanMPC(solver={"options": {"max_iter": 50, "eps_abs": 1e-4}}).solver.options == {
        "max_iter": 50, "eps_abs": 1e-4}
    assert QPRobustKoopmanMPC(solver="CLARABEL").solver.options == {}   # the budget is OSQP's option only
    # the warm-start strategy and the settings' warm start are one switch: "none" turns it off, a contradiction is refused
    assert QPRobustKoopmanMPC(warm_start="none").solver.warm_start is False
    assert QPRobustKoopmanMPC().solver.warm_start is True
    with pytest.raises(ValueError, match="solver.warm_start: false contradicts warm_start 'shifted'"):
        QPRobustKoopmanMPC(solver={"name": "OSQP", "warm_start": False})


# ---------------------------------------------------------------------------- data
@pytest.fixture(scope="module")
def duffing():
    exp = load_config("duffing_paper")
    env = make_env(exp)
    data = {sc.name: (sc, collect(env, exp.data.trajectories, exp.data.steps, 0,
                                  reset_options=sc.reset_options(), action_scale=exp.data.action_scale))
            for sc in exp.scenarios}
    yield env, data
    env.close()


def _start(env, c, sc):
    obs, _ = env.reset(seed=0, options=sc.reset_options())
    c.reset(np.asarray(obs, dtype=float), env.unwrapped.task)
    return np.asarray(obs, dtype=float)


def _params_by_name(problem):
    return {p.name(): p for p in problem.parameters()}


def _distances(S, U, psi_tr, u_tr):
    D = np.vstack([S[:, :-1] - psi_tr, U - u_tr])
    return D, np.linalg.norm(D, axis=0)


@pytest.mark.parametrize("norm", ["l1", "linf"])
def test_qp_is_a_qp_and_replaces_only_the_norms(duffing, norm):
    env, data = duffing
    sc, ds = data["case1"]
    c = QPRobustKoopmanMPC(norm=norm, **DEFAULTS).fit(ds)
    socp = RobustKoopmanMPC(tube="lipschitz", **DEFAULTS).fit(ds)
    assert set(c.layers_) == set(socp.layers_) == {"", "nominal", "soft"}
    n_aux = 3  # two-sided bound + the sum / max constraint replace one SOC constraint
    for layer, lp in c.layers_.items():
        ref = socp.layers_[layer].problem
        assert lp.problem.is_qp()
        tube = lp.s is not None
        assert tube == (layer == "")  # only the robust layer carries the tube here
        assert ref.is_qp() != tube
        assert len(lp.problem.constraints) == len(ref.constraints) + (n_aux - 1 if tube else 0)
        assert lp.problem.objective.expr.shape == ref.objective.expr.shape


@pytest.mark.parametrize("norm", ["l1", "linf"])
@pytest.mark.parametrize("scenario", ["case1", "case2"])
def test_backoffs_conservative_at_the_same_state(duffing, norm, scenario):
    """At the same state and data: the QP's least back-offs >= the SOCP's; its plan is SOCP-feasible; cost >=."""
    env, data = duffing
    sc, ds = data[scenario]
    # the CVXPY formulations: their variables hold the solutions compared here
    socp = RobustKoopmanMPC(tube="lipschitz", formulation="condensed", **DEFAULTS).fit(ds)
    qp = QPRobustKoopmanMPC(norm=norm, formulation="condensed", **DEFAULTS).fit(ds)
    x = _start(env, socp, sc)
    _start(env, qp, sc)
    ps, pq = _params_by_name(socp.problem_), _params_by_name(qp.problem_)
    assert set(ps) == set(pq)
    checked = 0
    for _ in range(10):
        u = socp.act(x)
        # the SOCP's data of this step (its robust problem), copied into the QP
        status_s, _ = solve_problem(socp.problem_, *cvxpy_solve_args(socp.solver))
        for name, p in ps.items():
            pq[name].value = p.value
        W = ps["tube_W"].value
        psi_tr, u_tr = ps["psi_tr"].value, ps["u_tr"].value
        k = psi_tr.shape[0] + u_tr.shape[0]
        if status_s == "optimal":
            # (1) the same plan: the least admissible s of the QP gives back-offs >= the SOCP's
            D, l2 = _distances(socp.S_.value, socp.U_.value, psi_tr, u_tr)
            s_qp = np.abs(D).sum(axis=0) if norm == "l1" else np.sqrt(k) * np.abs(D).max(axis=0)
            assert np.all(W @ s_qp >= W @ l2 - 1e-12)
            assert np.all(s_qp >= l2 - 1e-12)
        status_q, _ = solve_problem(qp.problem_, *cvxpy_solve_args(qp.solver))
        if status_q == "optimal":
            # (2) the QP's own plan is feasible for the SOCP with the same s: sound back-offs
            D, l2 = _distances(qp.S_.value, qp.U_.value, psi_tr, u_tr)
            s = qp.s_.value
            assert np.all(s >= l2 - 1e-4 * (1 + l2))
            # (3) a subset of the SOCP's feasible set: the optimum is no lower
            assert status_s == "optimal"
            assert qp.problem_.value >= socp.problem_.value * (1 - 1e-4) - 1e-6
            checked += 1
        x, *_ = env.step(np.asarray(u, dtype=np.float32))
        x = np.asarray(x, dtype=float)
    assert checked >= 3 or scenario == "case2"


@pytest.mark.parametrize("norm,warm", [("l1", "shifted"), ("linf", "previous"), ("l1", "none")])
def test_closed_loop_runs_and_records_stats(duffing, norm, warm):
    env, data = duffing
    sc, ds = data["case2"]
    c = QPRobustKoopmanMPC(norm=norm, warm_start=warm, **DEFAULTS).fit(ds)
    x = _start(env, c, sc)
    answered = []
    for t in range(25):
        u = c.act(x)
        st = c.last_stats
        assert u.shape == (1,) and np.all(np.isfinite(u))
        assert np.isfinite(st.solver_time_s) and st.solver_time_s >= 0
        assert st.status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate", "user_limit",
                             "inaccurate_rejected")
        if st.fallback in ("", "nominal", "soft", "soft-tube"):   # a layer of the QP answered
            answered.append(st.fallback)
            assert st.backoffs.shape == (c.horizon + 1, env.unwrapped.task.P.shape[0])
            assert np.all(st.backoffs >= -1e-6)
            assert st.extra["layer_status"] in ("optimal", "optimal_inaccurate")
        x, *_ = env.step(np.asarray(u, dtype=np.float32))
        x = np.asarray(x, dtype=float)
    assert answered, "no layer of the QP was solved"
    info = c.run_info()
    assert info["norm"] == norm and info["warm_start"] == warm
    assert 0.0 <= info["coverage"] <= 1.0
    assert c._numeric_solvers[""].settings.name == "OSQP"     # the robust layer went to OSQP, natively


def test_numeric_and_cvxpy_paths_agree(duffing):
    env, data = duffing
    sc, ds = data["case1"]
    fast = QPRobustKoopmanMPC(**DEFAULTS).fit(ds)
    plain = QPRobustKoopmanMPC(formulation="condensed", **DEFAULTS).fit(ds)
    assert type(plain.problem_) is cp.Problem
    x = _start(env, fast, sc)
    _start(env, plain, sc)
    u_fast, u_plain = fast.act(x), plain.act(x)
    assert fast.last_stats.status == plain.last_stats.status == "optimal"
    np.testing.assert_allclose(u_fast, u_plain, atol=1e-3)


def test_qp_with_clarabel(duffing):
    env, data = duffing
    sc, ds = data["case1"]
    c = QPRobustKoopmanMPC(solver="CLARABEL", **DEFAULTS).fit(ds)
    x = _start(env, c, sc)
    c.act(x)
    assert c.last_stats.status == "optimal"


def test_numeric_osqp_matches_fresh_solves_on_recorded_steps(duffing):
    """The updated, warm-started OSQP of the numeric layer answers as a fresh OSQP on CVXPY's form of the same data.

    (CVXPY's own cached OSQP path is not used as the reference: with osqp 1.1 its in-place
    updates can be rejected by OSQP's data validation, and it then answers for stale data.)
    """
    from rkmpc_bench.bench import rebuild_problem
    from rkmpc_bench.controllers.solvers import OSQP_DEFAULTS

    env, data = duffing
    sc, ds = data["case2"]
    # without the iteration budget: near the budget a warm and a cold start can end on either side of it
    c = QPRobustKoopmanMPC(solver={"options": {"max_iter": OSQP_DEFAULTS["max_iter"]}}, **DEFAULTS).fit(ds)
    x = _start(env, c, sc)
    agree, total, worst = 0, 0, 0.0
    for _ in range(20):
        u = c.act(x)
        for layer, lp in c.layers_.items():
            if layer not in c._numeric_solvers:
                continue
            data_l, layout = c.layer_data(layer)
            res = c._numeric_solvers[layer].solve(data_l)      # warm, updated in place
            fresh = rebuild_problem(lp.problem)
            fresh.solve(solver="OSQP", **{**OSQP_DEFAULTS, **c.solver.options})
            total += 1
            # under the iteration budget 'user_limit' and 'infeasible' are the same outcome (next layer)
            agree += (res.status in SOLVED) == (fresh.status in SOLVED)
            # the soft layer's exact penalty (weight 1e4) leaves OSQP's answers loose at eps 1e-5
            # (objectives of two 'optimal' OSQP answers measured up to 0.3% apart): statuses only
            if res.status == fresh.status == "optimal" and layer != "soft":
                assert res.objective == pytest.approx(fresh.value, rel=1e-4, abs=1e-6)
                a0, b0 = layout["u"]
                worst = max(worst, float(np.max(np.abs(lp.U.value.ravel(order="F") - res.x[a0:b0]))))
        x, *_ = env.step(np.asarray(u, dtype=np.float32))
        x = np.asarray(x, dtype=float)
    assert agree >= 0.95 * total, (agree, total)
    assert worst < 2e-3
