"""Nominal Koopman MPC and RK-MPC as printed: the maths and the fallback."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rkmpc_bench  # noqa: F401
from rkmpc_bench import StepStats
from rkmpc_bench.controllers.mpc import KoopmanMPC, chebyshev_center
from rkmpc_bench.controllers.nominal import NominalKoopmanMPC
from rkmpc_bench.controllers.registry import make_controller, resolve_controller
from rkmpc_bench.controllers.rkmpc_paper import PaperRobustKoopmanMPC, condition_14, prop3_radius
from rkmpc_bench.data import collect
from rkmpc_bench import Task, box_polytope

CASES = {"case1": ([0.5, 0.0], [-1.25, 0.0]), "case2": ([-0.5, -2.0], [0.0, 0.0])}


def _dataset(case="case1", seed=0, **env_kwargs):
    env = gym.make("rkmpc_bench/Duffing-v0", **env_kwargs)
    x0, target = CASES[case]
    ds = collect(env, 5, 6, seed, reset_options={"initial_state": x0, "target": target})
    return env, ds


def _closed_loop(env, ctrl, case, steps):
    x0, target = CASES[case]
    obs, _ = env.reset(options={"initial_state": x0, "target": target})
    ctrl.reset(obs, env.unwrapped.task)
    xs, stats = [obs], []
    for _ in range(steps):
        u = ctrl.act(obs)
        stats.append(ctrl.last_stats)
        obs, *_ = env.step(u)
        xs.append(obs)
    return np.array(xs), stats


def test_registry_and_user_classes():
    assert resolve_controller("nominal-kmpc") is NominalKoopmanMPC
    assert resolve_controller("rkmpc_bench.controllers.rkmpc_paper:PaperRobustKoopmanMPC") is PaperRobustKoopmanMPC
    with pytest.raises(ValueError, match="not a Controller"):
        resolve_controller("rkmpc_bench.task:Task")
    with pytest.raises(ValueError, match="horizon"):
        make_controller("nominal-kmpc", {"horizon": 0})
    with pytest.raises(ValueError, match="solver"):
        make_controller("nominal-kmpc", {"solver": "NOSUCHSOLVER"})


@pytest.mark.parametrize("formulation", ["numeric", "cvxpy"])
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_nominal_plan_obeys_model_and_constraints(case, formulation):
    env, ds = _dataset(case)
    ctrl = NominalKoopmanMPC(history="zeros", formulation=formulation).fit(ds)
    obs, _ = env.reset(options={"initial_state": CASES[case][0], "target": CASES[case][1]})
    task = env.unwrapped.task
    ctrl.reset(obs, task)
    u = ctrl.act(obs)
    st = ctrl.last_stats
    assert st.status == "optimal", st.status     # (7) is feasible at t = 0 for this seed's model, on both paths
    pb = ctrl.problem_
    m = ctrl.model_
    if formulation == "cvxpy":
        Psi, U = pb.Psi.value, pb.U.value
        # (7b): the plan follows the lifted linear model
        np.testing.assert_allclose(Psi[:, 1:], m.A_ @ Psi[:, :-1] + m.B_ @ U, atol=1e-6)
    else:   # the condensed plan: its states are the model's response to its inputs from the lifted state
        U = ctrl.plan_
        Psi = np.empty((m.A_.shape[0], U.shape[1] + 1))
        Psi[:, 0] = ctrl.psi_
        for t in range(U.shape[1]):
            Psi[:, t + 1] = m.A_ @ Psi[:, t] + m.B_ @ U[:, t]
        np.testing.assert_allclose(st.planned_states, (m.C_ @ Psi).T, atol=1e-9)
    # (6d), (6e) hold up to solver tolerance
    assert np.all(task.H @ U <= task.g[:, None] + 1e-6)
    assert np.all(task.P @ (m.C_ @ Psi[:, 1:]) <= task.q[:, None] + 1e-6)
    np.testing.assert_allclose(u, U[:, 0])
    assert st.solver_time_s > 0 and np.isfinite(st.objective)
    # the problem is built once: re-solving from another state reuses the same object
    problem_id = id(pb.problem)
    ctrl.act(obs)
    assert id(ctrl.problem_.problem) == problem_id


def test_condition_14_infeasible_for_hankel_models():
    """ERRATA 5: the shift rows make ||A + BK||_op >= 1 for every K, so (14) cannot hold."""
    _, ds = _dataset("case1")
    ctrl = PaperRobustKoopmanMPC(history="zeros").fit(ds)
    m = ctrl.model_
    assert ctrl.cond14_value_ > 1.0 and not ctrl.terminal_feasible_
    assert ctrl.cond14_value_ >= 1.0 + ctrl.L_eps_ - 1e-6
    rng = np.random.default_rng(0)
    for _ in range(50):
        K = rng.normal(scale=10.0 ** rng.uniform(-3, 2), size=(m.B_.shape[1], m.A_.shape[0]))
        assert np.linalg.norm(m.A_ + m.B_ @ K, 2) >= 1.0 - 1e-12
    assert ctrl.run_info()["terminal_feasible"] is False


def test_condition_14_feasible_without_delays():
    """Without delays (14) can hold: a contractive scalar system with a tiny L."""
    A = np.array([[0.5]])
    B = np.array([[1.0]])
    value, K, status = condition_14(A, B, L=0.01)
    assert value <= 1.0 and K is not None


def test_prop3_radius_ball_is_safe():
    """Prop. 3 (ERRATA 6): C Ball(Psi_st, r_max) in SafeSet and K-feedback inside U."""
    rng = np.random.default_rng(1)
    N, n, m = 5, 2, 1
    C = np.hstack([np.eye(n), np.zeros((n, N - n))])
    P, q = box_polytope([-3, -3], [0.75, 0.75])
    H, g = box_polytope([-1], [1])
    K = rng.normal(size=(m, N))
    x_st, u_st = np.array([-1.25, 0.0]), np.array([0.3])
    psi_st = np.concatenate([x_st, rng.normal(size=N - n)])
    r = prop3_radius(P, q, H, g, C, K, x_st, u_st)
    assert r > 0
    d = rng.normal(size=(2000, N))
    d *= r / np.linalg.norm(d, axis=1, keepdims=True)
    pts = psi_st + d
    assert np.all(P @ (C @ pts.T) <= q[:, None] + 1e-9)
    assert np.all(H @ (K @ d.T + u_st[:, None]) <= g[:, None] + 1e-9)
    # and it is the largest such radius: 1% beyond it, the worst direction of the active row leaves
    i = np.argmin([(q[j] - P[j] @ x_st) / np.linalg.norm(C.T @ P[j]) for j in range(len(q))])
    worst = psi_st + 1.01 * r * (C.T @ P[i]) / np.linalg.norm(C.T @ P[i])
    cu = [(g[j] - H[j] @ u_st) / np.linalg.norm(K.T @ H[j]) for j in range(len(g))]
    if min(cu) > r * (1 + 1e-9):  # a state row is active
        assert P[i] @ (C @ worst) > q[i]
    else:  # an input row is active
        j = int(np.argmin(cu))
        d_j = 1.01 * r * (K.T @ H[j]) / np.linalg.norm(K.T @ H[j])
        assert H[j] @ (K @ d_j + u_st) > g[j]


def test_paper_backoffs_satisfy_15_and_cover_the_true_deviation():
    """Prop. 4 as implemented: (15a)/(15b) hold at the solution, and with a *valid* Lipschitz
    constant the true lifted trajectory under the planned inputs stays within the back-offs."""
    rng = np.random.default_rng(3)
    # known system: linear part plus a small smooth nonlinearity, written as a tiny env-free dataset
    A0 = np.array([[1.0, 0.1], [-0.05, 0.95]])
    B0 = np.array([[0.0], [0.1]])
    c = 0.02

    def f(x, u):
        return A0 @ x + B0 @ u + c * np.array([0.0, np.sin(x[0])])

    from rkmpc_bench.data import Dataset, Trajectory
    P, q = box_polytope([-50, -50], [50, 50])  # wide: with a valid L the printed (15b) grows fast
    H, g = box_polytope([-1], [1])
    task = Task(P, q, H, g, target=[1.0, 0.0], dt=0.1, state_names=("a", "b"), input_names=("u",))
    trajs = []
    for _ in range(6):
        x = rng.uniform(-0.5, 0.5, 2)
        xs, us = [x], []
        for _ in range(8):
            u = rng.uniform(-1, 1, 1)
            x = f(x, u)
            xs.append(x)
            us.append(u)
        trajs.append(Trajectory(np.array(xs), np.array(us)))
    ds = Dataset(tuple(trajs), task)
    # a valid Lipschitz constant of eps_x (Prop. 1): L_f + ||C [A B]|| with L_f <= ||[A0 B0]|| + c
    probe = PaperRobustKoopmanMPC(d_x=1, d_u=1, horizon=4, terminal="none").fit(ds)
    m = probe.model_
    L_f = np.linalg.norm(np.hstack([A0, B0]), 2) + c
    L_valid = L_f + np.linalg.norm(np.hstack([m.A_data_, m.B_data_]), 2)
    ctrl = PaperRobustKoopmanMPC(d_x=1, d_u=1, horizon=4, terminal="none",
                                 lipschitz_factor=L_valid / probe.L_eps_).fit(ds)
    assert ctrl.L_eps_ == pytest.approx(L_valid)
    x0 = np.array([0.1, 0.0])
    ctrl.reset(x0, task)
    ctrl.act(x0)
    st = ctrl.last_stats
    assert st.status in ("optimal", "optimal_inaccurate"), st.status
    S, U = ctrl.S_.value, ctrl.U_.value
    Delta, Gamma = ctrl.Delta_.value, ctrl.Gamma_.value
    T = ctrl.horizon
    L = ctrl.L_eps_
    psi_tr, u_tr = ctrl.psi_tr_.value, ctrl.u_tr_.value
    dist = np.linalg.norm(np.vstack([S[:, :-1] - psi_tr, U - u_tr]), axis=0)
    A_norm = np.linalg.norm(m.A_, 2)
    tol = 1e-5 * (1 + np.abs(Delta).max())
    assert np.all(Delta[1:] >= L * dist + (A_norm + L) * Delta[:-1] - tol)          # (15b)
    pn = np.linalg.norm(P, axis=1)
    pca = np.linalg.norm(P @ m.C_ @ m.A_, axis=1)
    assert np.all(Gamma >= np.outer(L * pn, dist) + np.outer(pca + L * pn, Delta[:-1]) - tol)  # (15a)
    # the true system under the planned inputs, lifted with the same rule
    x = x0.copy()
    psi = ctrl.lifting_.initial(x)
    for t in range(T):
        x_next = f(x, U[:, t])
        psi = ctrl.lifting_.update(psi, U[:, t], x_next)
        x = x_next
        dev = np.abs(P @ (m.C_ @ (psi - S[:, t + 1])))
        assert np.all(dev <= Gamma[:, t] + 1e-7), (t, dev, Gamma[:, t])
        assert np.linalg.norm(psi - S[:, t + 1]) <= Delta[t + 1] + 1e-7


class _FailsAfterFirst(KoopmanMPC):
    """Solves (7) once, then reports every solve as infeasible."""

    name = "fails-after-first"

    def _build(self, task):
        self.calls = 0

    def _solve(self, psi):
        self.calls += 1
        if self.calls == 1:
            T = self.horizon
            plan = np.linspace(-0.5, 0.5, T)[None, :]
            return plan, StepStats(0.001, "optimal", 1.0)
        return None, StepStats(0.001, "infeasible")


def test_fallback_shifted_then_default():
    env, ds = _dataset("case1")
    ctrl = _FailsAfterFirst(horizon=4).fit(ds)
    obs, _ = env.reset()
    ctrl.reset(obs, env.unwrapped.task)
    plan = np.linspace(-0.5, 0.5, 4)
    kinds, actions = [], []
    for _ in range(6):
        actions.append(float(ctrl.act(obs)[0]))
        kinds.append(ctrl.last_stats.fallback)
    assert kinds == ["", "shifted", "shifted", "shifted", "default", "default"]
    np.testing.assert_allclose(actions[:4], plan)
    centre = chebyshev_center(env.unwrapped.task.H, env.unwrapped.task.g)
    np.testing.assert_allclose(actions[4:], centre[0])


def test_infeasible_setup_falls_back_and_never_raises():
    """A force too weak to keep y_p <= 0.05 makes (7) and (18) infeasible: fallbacks act, no crash."""
    for cls in (NominalKoopmanMPC, PaperRobustKoopmanMPC):
        env, ds = _dataset("case1", max_force=0.01, state_upper=(0.75, 0.05))
        ctrl = cls(history="zeros").fit(ds)
        xs, stats = _closed_loop(env, ctrl, "case1", 15)
        assert any(s.status not in ("optimal", "optimal_inaccurate") for s in stats)
        assert any(s.fallback for s in stats)
        assert all(np.all(np.isfinite(x)) for x in xs)


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_paper_rkmpc_reports_l_eps_and_runs(case):
    env, ds = _dataset(case)
    ctrl = PaperRobustKoopmanMPC(history="zeros").fit(ds)
    info = ctrl.run_info()
    assert 0 < info["L_eps"] < 1 and info["L_eps"] == info["L_eps_lower"]
    assert info["A_norm"] >= 1.0  # a Hankel model never contracts in the operator norm (ERRATA 12)
    xs, stats = _closed_loop(env, ctrl, case, 10)
    assert len(stats) == 10 and all(np.isfinite(s.solver_time_s) for s in stats)


def test_a_controller_that_does_not_report_its_stats_never_gets_the_previous_steps():
    # the runner clears last_stats before each act: a forgetful controller's steps are 'unreported', with a warning
    import warnings

    from rkmpc_bench.controllers.base import UNREPORTED, Controller, StepStats, timed_act

    class Forgetful(Controller):
        calls = 0

        def fit(self, dataset):
            return self

        def reset(self, obs, task):
            pass

        def act(self, obs):
            self.calls += 1
            if self.calls == 1:
                self.last_stats = StepStats(solver_time_s=0.5, status="optimal")
            return np.zeros(1)

    c = Forgetful()
    _, first, wall, _ = timed_act(c, np.zeros(2))
    assert first.status == "optimal" and wall >= 0.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, second, _, _ = timed_act(c, np.zeros(2))
    assert second.status == UNREPORTED and np.isnan(second.solver_time_s)       # not the previous step's 0.5
    assert second is not first and any("did not set last_stats" in str(w.message) for w in caught)


def test_solver_settings_are_one_object():
    """``solver`` takes a name or ``{name, options, warm_start, reuse}``; old configs' ``solver_options`` still read."""
    from rkmpc_bench.controllers.solvers import SolverSettings

    c = make_controller("nominal-kmpc", {"solver": {"name": "ecos", "options": {"max_iters": 50}}})
    assert c.solver == SolverSettings("ECOS", {"max_iters": 50})
    assert make_controller("rkmpc", {"solver": {"options": {"max_iter": 50}}}).solver == SolverSettings(
        "CLARABEL", {"max_iter": 50})                                # no name: the controller's default solver
    assert make_controller("rkmpc", {}).qp_solver == SolverSettings("DAQP", {"eta_prox": 1e-10})
    assert make_controller("rkmpc", {"qp_solver": None}).qp_solver is None
    # the keys of configs written before (the committed results' config.yaml): the same settings
    legacy = [({"solver": "ECOS", "solver_options": {"max_iters": 50}}, {"solver": {"name": "ECOS", "options": {
        "max_iters": 50}}}), ({"solver_options": {"max_iter": 5}, "qp_solver_options": {"iter_limit": 9}},
                              {"solver": {"options": {"max_iter": 5}}, "qp_solver": {"options": {"iter_limit": 9}}})]
    for old, new in legacy:
        a, b = make_controller("rkmpc", old), make_controller("rkmpc", new)
        assert (a.solver, a.qp_solver) == (b.solver, b.qp_solver)
    a = make_controller("rkmpc", {}, defaults={"solver": "CLARABEL", "solver_options": {"max_iter": 50}, "Q": 1.0})
    assert a.solver == SolverSettings("CLARABEL", {"max_iter": 50})
    with pytest.raises(ValueError, match="solver_options and solver both give"):
        make_controller("rkmpc", {"solver": {"name": "ECOS", "options": {}}, "solver_options": {"max_iters": 5}})
    with pytest.raises(ValueError, match="unknown parameter 'solver_options'"):
        make_controller("pid-hover", {"solver_options": {}})
    with pytest.raises(ValueError, match="solver: 'NOSUCH' is not installed"):
        make_controller("rkmpc", {"solver": {"name": "nosuch"}})
    with pytest.raises(ValueError, match="qp_solver: 'SCS' has no numeric path"):
        make_controller("rkmpc", {"qp_solver": "SCS"})


#: The controllers of ``results/paper/quadrotor_waypoint/config.yaml`` as committed before the solver settings
#: became one object (at d14e475): the legacy ``solver_options`` key, which results folders of that time hold.
LEGACY_QUADROTOR_CONTROLLERS = """
- {name: nominal-kmpc, label: nominal-kmpc, params: {ridge: 0.0, history: zeros, solver: ECOS,
   solver_options: {max_iters: 50}}}
- {name: rkmpc-paper, label: rkmpc-paper, params: {ridge: 0.0, history: zeros, solver: ECOS,
   solver_options: {max_iters: 50}}}
- {name: rkmpc, label: rkmpc, params: {relative: [x, y, z], solver_options: {max_iter: 50}}}
- {name: rkmpc, label: rkmpc-lipschitz, params: {relative: [x, y, z], tube: lipschitz,
   solver_options: {max_iter: 50}}}
- {name: pid-hover, label: pid-hover, params: {}}
"""


def test_committed_configs_with_solver_options_still_read():
    """Controllers written with ``solver_options`` (results folders of earlier versions) are those the config makes now."""
    import yaml

    from rkmpc_bench import load_config

    defaults = {"d_x": 2, "d_u": 2, "horizon": 15, "Q": [1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1],
                "R": 0.1}
    old = yaml.safe_load(LEGACY_QUADROTOR_CONTROLLERS)
    new = load_config("quadrotor_waypoint").controllers
    assert [c["label"] for c in old] == [c.label for c in new][:len(old)]   # oracle-nmpc joined the config since
    for a, b in zip(old, new):
        ca, cb = make_controller(a["name"], a["params"], defaults), b.make()
        assert getattr(ca, "solver", None) == getattr(cb, "solver", None), a["label"]
        assert getattr(ca, "qp_solver", None) == getattr(cb, "qp_solver", None), a["label"]
