"""The sound RK-MPC: the tube bound, the ridge rule, online refit, coverage and the fallback layers."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from rkmpc_bench.controllers.solvers import QPData
from hypothesis import example, given, settings
from hypothesis import strategies as st

import rkmpc_bench  # noqa: F401
from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC
from rkmpc_bench.controllers.tube import one_step_covered, tube_backoffs, tube_matrices
from rkmpc_bench.data import Trajectory, collect
from rkmpc_bench.koopman import KoopmanModel, select_ridge, steady_state
from rkmpc_bench import Task, box_polytope
from _helpers_toy import toy_dataset

A0 = np.array([[1.0, 0.1], [-0.1, 0.97]])
B0 = np.array([[0.0], [0.1]])
C_NL = 0.05  # strength of the nonlinearity: f(x, u) = A0 x + B0 u + C_NL [0, sin(x_0)]


def f_true(x, u):
    return A0 @ x + B0 @ u + C_NL * np.array([0.0, np.sin(x[0])])


def _system_dataset(rng, n_traj=6, steps=8):
    P, q = box_polytope([-5, -5], [5, 5])
    H, g = box_polytope([-1], [1])
    task = Task(P, q, H, g, target=[0.5, 0.0], dt=0.1, state_names=("a", "b"), input_names=("u",))
    return toy_dataset(rng, n_traj, steps, step=f_true, task=task)


def _valid_L(model):
    """Prop. 1: eps_x is (L_f + ||C [A B]||)-Lipschitz, with L_f <= ||[A0 B0]|| + C_NL."""
    L_f = np.linalg.norm(np.hstack([A0, B0]), 2) + C_NL
    return L_f + np.linalg.norm(np.hstack([model.A_data_, model.B_data_]), 2)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), d=st.integers(0, 2), T=st.integers(1, 12))
def test_tube_contains_the_true_trajectory(seed, d, T):
    """The tube bound (controllers/tube.py) with a valid L: true lifted trajectories stay inside."""
    rng = np.random.default_rng(seed)
    ds = _system_dataset(rng)
    m = KoopmanModel(d_x=d, d_u=d, ridge=1e-3).fit(ds)
    L = _valid_L(m)
    lift = m.lifting_
    P = ds.task.P
    tm = tube_matrices(m.A_, m.E_, P @ m.C_, L, T)
    Zp = np.hstack([m.psi_train_, m.u_train_])

    def eps(psi, u):
        return f_true(psi[:2], u) - m.A_data_ @ psi - m.B_data_ @ u

    for _ in range(5):
        x0 = rng.uniform(-1, 1, 2)
        U = rng.uniform(-1, 1, (T, 1))
        idx = rng.integers(0, Zp.shape[0], T)  # any data points: the bound holds for every choice
        psi = S = lift.initial(x0)
        s = np.empty(T)
        devs, norms = [], []
        for j in range(T):
            z_tr = Zp[idx[j]]
            s[j] = np.linalg.norm(np.concatenate([S, U[j]]) - z_tr)
            eps_sur = eps(z_tr[:-1], z_tr[-1:])
            S = m.A_ @ S + m.B_ @ U[j] + m.E_ @ eps_sur
            psi = lift.update(psi, U[j], f_true(psi[:2], U[j]))
            devs.append(np.abs(P @ (m.C_ @ (psi - S))))
            norms.append(np.linalg.norm(psi - S))
        gamma = tube_backoffs(tm, s)
        delta = tm.delta(s)
        for t in range(T):
            assert np.all(devs[t] <= gamma[:, t] * (1 + 1e-9) + 1e-12), (t, devs[t], gamma[:, t])
            assert norms[t] <= delta[t + 1] * (1 + 1e-9) + 1e-12


def test_tube_is_tighter_than_the_paper_recursion():
    """The response tube never exceeds (15a)/(15b) and is far below it for a non-contractive A."""
    rng = np.random.default_rng(0)
    m = KoopmanModel(d_x=2, d_u=2, ridge=1e-3).fit(_system_dataset(rng))
    L, T = 0.05, 10
    P = box_polytope([-5, -5], [5, 5])[0]
    tm = tube_matrices(m.A_, m.E_, P @ m.C_, L, T)
    s = rng.uniform(0, 1, T)
    ours = tube_backoffs(tm, s)
    A_norm = np.linalg.norm(m.A_, 2)
    delta = np.zeros(T + 1)
    paper = np.zeros_like(ours)
    pn = np.linalg.norm(P, axis=1)
    pca = np.linalg.norm(P @ m.C_ @ m.A_, axis=1)
    for t in range(1, T + 1):
        paper[:, t - 1] = pn * L * s[t - 1] + (pca + L * pn) * delta[t - 1]
        delta[t] = L * s[t - 1] + (A_norm + L) * delta[t - 1]
    assert np.all(ours <= paper + 1e-12)
    assert A_norm > 1.0 and ours[:, -1].max() < paper[:, -1].max()


def test_tube_matrices_are_nonnegative_and_causal():
    rng = np.random.default_rng(2)
    m = KoopmanModel(d_x=3, d_u=3, ridge=1e-2).fit(_system_dataset(rng))
    tm = tube_matrices(m.A_, m.E_, np.eye(m.A_.shape[0])[:4], 0.1, 8)
    assert np.all(tm.W >= 0) and np.all(tm.M >= 0)
    for t in range(8):  # the back-off at step t+1 depends on s_0..s_t only
        assert np.all(tm.W[:, t, t + 1:] == 0)
    assert tm.W_stacked().shape == (8 * 4, 8)
    np.testing.assert_allclose(tm.W_stacked()[3 * 4 + 2], tm.W[2, 3])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(2, 12), T=st.integers(1, 16), L=st.floats(0.0, 3.0))
@example(seed=0, N=4, T=16, L=3.0)  # cond(I - L D) = 5.9e11: failed the former fixed rtol of 1e-8 (CI, 2026-12-23)
def test_tube_matrices_match_their_definition(seed, N, T, L):
    """M = L (I - L D)^-1 and W[i, t-1, :] = sum_{j<t} G[i, t-1-j] M[j, :], from explicit loops and inverses."""
    rng = np.random.default_rng(seed)
    n = min(2, N)
    A = rng.normal(size=(N, N)) * rng.uniform(0.1, 1.5) / np.sqrt(N)
    E = np.eye(N)[:, :n]
    rows = rng.normal(size=(3, N))
    tm = tube_matrices(A, E, rows, L, T)
    AkE = [E]
    for _ in range(1, T):
        AkE.append(A @ AkE[-1])
    op = [np.linalg.norm(x, 2) for x in AkE]
    D = np.array([[op[t - 1 - j] if j < t else 0.0 for j in range(T)] for t in range(T + 1)])
    M = L * np.linalg.inv(np.eye(T) - L * D[:T])
    W = np.zeros((3, T, T))
    for i in range(3):
        for t in range(1, T + 1):
            for j in range(t):
                W[i, t - 1] += np.linalg.norm(rows[i] @ AkE[t - 1 - j]) * M[j]
    # Both sides carry rounding: the explicit inverse leaves rounding-level entries where the exact result is 0
    # (above the diagonal), and a computed inverse is only accurate to about cond(I - L D) * eps relative to its
    # norm (the forward-error bound of inversion). Large L and T make (I - L D) ill-conditioned (hypothesis found
    # L = 3, T = 16 with cond 5.9e11, entries up to 1.3e10, agreeing to 5e-8 relative), so the tolerance is the
    # bound's, normwise, on top of 1e-8.
    tol = 1e-8 + 16 * np.finfo(float).eps * np.linalg.cond(np.eye(T) - L * D[:T])
    np.testing.assert_allclose(tm.D, D, rtol=1e-12, atol=0.0)  # operator norms: no inverse here
    for got, want in ((tm.M, M), (tm.W, W)):
        scale = max(1.0, float(np.linalg.norm(want)))
        assert float(np.linalg.norm(got - want)) <= tol * scale, (float(np.linalg.norm(got - want)) / scale, tol)


def _duffing(case=2, seed=0, **kw):
    env = gym.make("rkmpc_bench/Duffing-v0", **kw)
    x0, tgt = {1: ([0.5, 0.0], [-1.25, 0.0]), 2: ([-0.5, -2.0], [0.0, 0.0])}[case]
    ds = collect(env, 5, 6, seed, reset_options={"initial_state": x0, "target": tgt})
    return env, ds, x0, tgt


def test_ridge_rule_keeps_the_model_from_amplifying():
    for case in (1, 2):
        for seed in range(3):
            _, ds, *_ = _duffing(case, seed)
            lam, table = select_ridge(ds, 3, 3, "repeat")
            m = KoopmanModel(d_x=3, d_u=3, ridge=lam).fit(ds)
            plain = KoopmanModel(d_x=3, d_u=3, ridge=0.0).fit(ds)
            assert m.A_norm_ <= 1.5 and m.spectral_radius_ <= 1.1
            assert plain.A_norm_ > m.A_norm_
            assert table[0]["ridge"] == 0.0


def test_online_refit_equals_a_batch_fit_on_all_data():
    env, ds, x0, tgt = _duffing(1)
    c = RobustKoopmanMPC(ridge=0.01, online="refit", online_ridge="fixed").fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    states, actions = [obs], []
    for _ in range(10):
        u = c.act(obs)
        obs, *_ = env.step(u)
        states.append(obs)
        actions.append(u)
    c.act(obs)  # observes the last transition
    closed = Trajectory(np.array(states), np.array(actions))
    batch = KoopmanModel(d_x=3, d_u=3, ridge=0.01).fit(ds.extended([closed]))
    np.testing.assert_allclose(c.A_data_, batch.A_data_, atol=1e-8)
    np.testing.assert_allclose(c.B_data_, batch.B_data_, atol=1e-8)
    assert c.online_points_ == 10


def test_offset_free_steady_state():
    _, ds, *_ = _duffing(1)
    m = KoopmanModel(d_x=3, d_u=3, ridge=0.01).fit(ds)
    d = np.array([0.01, -0.02])
    x_st = np.array([-1.25, 0.0])
    psi_st, u_st, res = steady_state(m.lifting_, m.A_data_, m.B_data_, x_st, offset=d)
    np.testing.assert_allclose(m.A_data_ @ psi_st + m.B_data_ @ u_st + d, x_st, atol=max(res, 1e-9) * 1.01 + 1e-12)


def test_coverage_counts_the_one_step_bound():
    assert one_step_covered([0.1, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0], 0.1)[0]
    assert not one_step_covered([0.2, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0], 0.1)[0]
    env, ds, x0, tgt = _duffing(1)
    c = RobustKoopmanMPC(online="none", tube="lipschitz").fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    hits = checks = 0
    prev = None
    for _ in range(12):
        if prev is not None and c.last_stats.fallback in ("", "nominal", "soft"):
            z, eps0, ztr, L, psi_prev, u_prev = prev
            err = obs - c.A_data_ @ psi_prev - c.B_data_ @ u_prev
            hits += one_step_covered(err, eps0, z, ztr, L)[0]
            checks += 1
        u = c.act(obs)
        last = c.lipschitz_tube_.last_plan_
        prev = (*last, c.psi_, u) if last is not None else None
        obs, *_ = env.step(u)
    c.act(obs)
    info = c.run_info()
    assert info["coverage_steps"] == checks + (prev is not None)
    assert 0.0 <= info["coverage"] <= 1.0


@pytest.mark.parametrize("tube", ["lipschitz", "conformal"])
def test_fallback_layers_answer_in_order_and_are_safest_possible(tube):
    # a tiny force cannot keep y_p <= 0.05: tube and nominal layers are infeasible, 'soft' answers
    env, ds, x0, tgt = _duffing(1, max_force=0.01, state_upper=(0.75, 0.05))
    c = RobustKoopmanMPC(online="none", tube=tube).fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    kinds = []
    for _ in range(12):
        u = c.act(obs)
        kinds.append(c.last_stats.fallback)
        assert np.all(np.abs(u) <= 1 + 1e-6)
        obs, *_ = env.step(u)
    assert "soft" in kinds
    assert all(k in ("", "tube-prefix", "nominal", "soft", "shifted", "default") for k in kinds)
    if tube != "lipschitz":
        return   # the conformal plans' own tube: test_conformal.py
    # the robust problem answered whenever it could: with a huge input the tube is feasible at t = 0
    env, ds, x0, tgt = _duffing(1)
    # the CVXPY formulation, whose variables (s among them) hold the solution (the numeric one: test_numeric.py)
    c = RobustKoopmanMPC(online="none", tube="lipschitz", formulation="condensed").fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    c.act(obs)
    assert c.last_stats.fallback == "" and c.last_stats.status == "optimal"
    # the reported back-offs are the plan's own tube: W s* with s*_j = ||d_j|| (the least admissible s),
    # no larger than the solver's W s, and the plan meets the tightened constraints with them
    S, U = c.S_.value, c.U_.value
    s_star = np.linalg.norm(np.vstack([S[:, :-1] - c.psi_tr_.value, U - c.u_tr_.value]), axis=0)
    assert np.all(c.s_.value >= s_star - 1e-6)
    gamma = tube_backoffs(c.tube_, s_star)
    np.testing.assert_allclose(c.last_stats.backoffs[1:].T, gamma, atol=1e-7)
    assert np.all(gamma <= tube_backoffs(c.tube_, c.s_.value) + 1e-9)
    X = (c.task_.P @ c.model_.C_ @ S[:, 1:])
    assert np.all(X + gamma <= c.task_.q[:, None] + 1e-6)


def _prefix_feasible(c, K) -> bool:
    """Independent check (CVXPY + Clarabel, from the step's numbers): a plan with the tube at its first K steps."""
    import cvxpy as cp
    task, T = c.task_, c.horizon
    n_s, N = task.P.shape[0], c.psi0_.shape[0]
    m = c.model_.B_.shape[1]
    U = cp.Variable((m, T))
    S = cp.reshape(c.free_.value + c.pred_.value @ cp.vec(U, order="F"), (N, T + 1), order="F")
    s = cp.Variable(T, nonneg=True)
    Z = cp.vstack([S[:, :-1], U]) - c.z_prev_.value[:, None] @ np.ones((1, T))
    D = cp.multiply(1.0 / c.calibrated_tube_.scale_[:, None], Z)
    cons = [task.H @ U <= task.g[:, None] @ np.ones((1, T)), D <= np.ones((D.shape[0], 1)) @ s[None, :],
            -D <= np.ones((D.shape[0], 1)) @ s[None, :]]
    X = task.P @ c.model_.C_ @ S[:, 1:]
    Gamma = cp.reshape(c._W_value @ s, (n_s, T), order="F") + c._gamma_value
    cons += [X[:, :K] + Gamma[:, :K] <= task.q[:, None] @ np.ones((1, K)), X <= task.q[:, None] @ np.ones((1, T))]
    prob = cp.Problem(cp.Minimize(0), cons)
    prob.solve(solver="CLARABEL")
    return prob.status == "optimal"


@pytest.mark.parametrize("formulation", ["numeric", "condensed"])
def test_tube_prefix_layer_keeps_the_tube_for_the_largest_feasible_number_of_steps(formulation):
    # Van der Pol, 20-step horizon: the whole-horizon tube is infeasible in the first steps of a set-point change
    env = gym.make("rkmpc_bench/VanDerPol-v0", dt=0.05, substeps=5)
    opts = {"initial_state": [-0.5, 0.0], "target": [0.5, 0.0]}
    ds = collect(env, 10, 20, 0, reset_options=opts)
    c = RobustKoopmanMPC(horizon=20, formulation=formulation).fit(ds)
    assert c.fallback_layers == ("tube-prefix", "nominal", "shifted-tube", "soft")   # the calibrated tube's default
    assert RobustKoopmanMPC(tube="lipschitz").fallback_layers == ("nominal", "soft")
    obs, _ = env.reset(seed=0, options=opts)
    c.reset(obs, env.unwrapped.task)
    seen = kept = 0
    for t in range(15):
        u = c.act(obs)
        st = c.last_stats
        psi = c.psi0_.value
        nominal = c.layers_["nominal"]
        if st.fallback == "nominal":        # the untightened plan answered: its next state keeps the one-step tube
            assert c._one_step_safe(psi, st.planned_inputs.T, c._last_S)
            kept += 1
        if st.fallback == "tube-prefix":    # ... and here it did not
            if formulation == "numeric":     # the nominal layer's plan at this step's data, solved again
                c._solve_layer(nominal, psi)
                Un = c._layer_solution(nominal)[0]
            else:
                Un = np.array(nominal.U.value)
            assert not c._one_step_safe(psi, Un, c._surrogate_value(Un, nominal))
        if st.fallback == "tube-prefix" and c._incremental_now():
            K = st.extra["tube_steps"]
            assert 1 <= K < c.horizon and not st.extra["certified"]
            assert st.backoffs.shape == (K + 1, c.task_.P.shape[0])      # the tube is claimed for k <= K only
            X = st.planned_states[1:K + 1] @ c.task_.P.T
            assert np.all(X + st.backoffs[1:] <= c.task_.q + 1e-6)       # and the plan keeps it
            assert _prefix_feasible(c, K) and not _prefix_feasible(c, K + 1)
            rows = runner_plan_rows(t, st, c.task_)
            assert all(("backoff_0" in r) == (r["k"] <= K) for r in rows) and len(rows) == c.horizon + 1
            seen += 1
        obs, *_ = env.step(u)
    assert seen >= 3 and kept >= 1, (seen, kept)


def _tube_violation(c, U, S) -> float:
    """``sum_{i,k} max(0, p_i' C S_k + Gamma_{i,k} - q_i)`` with the plan's own back-offs (rkmpc's report)."""
    task = c.task_
    Gamma = c._plan_gamma(U, S)
    X = task.P @ c.model_.C_ @ S[:, 1:]
    return float(np.sum(np.maximum(0.0, X + Gamma - task.q[:, None])))


@pytest.mark.parametrize("formulation", ["numeric", "condensed"])
def test_elastic_tube_violates_the_tube_no_more_than_the_untightened_plan(formulation):
    """The elastic-tube layer (item 7) minimises cost + rho * (tube violation) over the nominal layer's feasible set.

    So, at every step, from the same numbers: it is feasible exactly when ``nominal`` is, its plan keeps the
    untightened constraints, and its tube violation is at most that of the nominal plan (``J_e + rho v_e <=
    J_n + rho v_n`` with ``J_e >= J_n``); where the robust layer is feasible its violation is zero up to
    ``(J_r - J_n) / rho``. Checked on Duffing's weak actuator, whose tube is infeasible at the first steps.
    """
    env, ds, x0, tgt = _duffing(2, 0, max_force=2.0)
    layers = ("tube-prefix", "elastic-tube", "shifted-tube", "soft")
    c = RobustKoopmanMPC(formulation=formulation, prefix_search="longest", fallback_layers=layers).fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    task = env.unwrapped.task
    checked = positive = 0
    kinds = set()
    for t in range(40):
        u = c.act(obs)
        kinds.add(c.last_stats.fallback)
        if c._incremental_now():
            psi = c.psi0_.value
            plans = {}
            for name in ("nominal", "elastic-tube", ""):
                lp = c.layers_[name]
                status, _ = c._solve_layer(lp, psi)
                if c.solved(status):
                    U = c._layer_solution(lp)[0]
                    plans[name] = (U, c._surrogate_value(U, lp))
            assert ("nominal" in plans) == ("elastic-tube" in plans)
            if "nominal" in plans:
                U, S = plans["elastic-tube"]
                assert np.all(task.P @ c.model_.C_ @ S[:, 1:] <= task.q[:, None] + 1e-6)   # untightened, hard
                v_e, v_n = _tube_violation(c, U, S), _tube_violation(c, *plans["nominal"])
                assert v_e <= v_n + 1e-6 * (1.0 + v_n), (t, v_e, v_n)
                if "" in plans:
                    assert v_e <= 1e-4, (t, v_e)
                checked += 1
                positive += v_n > 1e-6
        obs, *_ = env.step(u)
    assert checked >= 20 and positive >= 3, (checked, positive)
    assert "nominal" not in kinds          # "longest": the tube-prefix layer never passes the untightened plan on


def _vdp_setpoint(**kw):
    """Van der Pol's set-point change (10 x 20 samples, 20-step horizon), reset: its tube is infeasible at first."""
    env = gym.make("rkmpc_bench/VanDerPol-v0", dt=0.05, substeps=5)
    opts = {"initial_state": [-0.5, 0.0], "target": [0.5, 0.0]}
    c = RobustKoopmanMPC(horizon=20, **kw).fit(collect(env, 10, 20, 0, reset_options=opts))
    obs, _ = env.reset(seed=0, options=opts)
    c.reset(obs, env.unwrapped.task)
    return env, c, obs


def test_longest_prefix_search_always_answers_with_the_longest_feasible_prefix():
    env, c, obs = _vdp_setpoint(prefix_search="longest")
    seen = 0
    for t in range(12):
        u = c.act(obs)
        st = c.last_stats
        if st.fallback == "nominal" and c._incremental_now():
            assert not _prefix_feasible(c, 1)   # only where no prefix holds: never the untightened plan first
        if st.fallback == "tube-prefix" and c._incremental_now():
            K = st.extra["tube_steps"]
            assert _prefix_feasible(c, K) and not _prefix_feasible(c, K + 1)
            seen += 1
        obs, *_ = env.step(u)
    assert seen >= 5
    with pytest.raises(ValueError, match="prefix_search: expected one of"):
        RobustKoopmanMPC(prefix_search="shortest")


def test_nominal_test_steps_passes_the_untightened_plan_only_when_its_first_states_keep_the_tube():
    """``nominal_test_steps = k``: the tube-prefix layer's nominal answer keeps the plan's own tube at its first k
    steps; with k = 1 the k-step test is the one-step test, step for step."""
    env, c, obs = _vdp_setpoint(nominal_test_steps=4)
    passed = 0
    for t in range(40):
        u = c.act(obs)
        st = c.last_stats
        if st.planned_inputs is not None and c._last_S is not None:
            U = st.planned_inputs.T
            S = c._last_S
            assert c._tube_kept(U, S, 1) == c._one_step_safe(c.psi0_.value, U, S)
            n_s = c.task_.P.shape[0]
            assert c._tube_kept(U, S, 4) == c._tube_kept(U, S, np.full(n_s, 4))   # per-row steps, all the same
            if st.fallback == "nominal" and st.extra["tube_steps"] == 0 and c._incremental_now():
                if c._tube_kept(U, S, 4):
                    passed += 1
                else:        # the standalone nominal layer: no prefix of the tube was feasible
                    assert not _prefix_feasible(c, 1)
        obs, *_ = env.step(u)
    assert passed >= 1
    for bad in (0, 21, 2.5, True):
        with pytest.raises(ValueError, match="nominal_test_steps"):
            RobustKoopmanMPC(horizon=20, nominal_test_steps=bad)
    with pytest.raises(ValueError, match="nominal_test_steps: only the calibrated tube"):
        RobustKoopmanMPC(tube="lipschitz", nominal_test_steps=2)
    # the default "auto" is the calibrated tube's; the other tubes keep the one-step test under it
    assert RobustKoopmanMPC(tube="lipschitz")._test_steps() == 1


def test_default_test_passes_only_plans_the_one_step_test_passes():
    """The default ``nominal_test_steps="auto"`` tests each row over its response delay (Duffing: 2 on the positions),
    so every untightened plan it lets act keeps the one-step tube too; the ones it withholds are answered by a prefix
    or, where none is feasible, by the standalone nominal layer."""
    env = gym.make("rkmpc_bench/Duffing-v0", max_force=2.0)          # weak_actuator (configs/duffing_stress.yaml)
    opts = {"initial_state": [-0.5, -2.0], "target": [0.0, 0.0]}
    c = RobustKoopmanMPC(d_x=3, d_u=3, horizon=10, Q=[1.0, 1.0], R=0.01).fit(
        collect(env, 5, 6, 0, reset_options=opts))
    obs, _ = env.reset(seed=0, options=opts)
    c.reset(obs, env.unwrapped.task)
    assert c.nominal_test_steps == "auto" and c.test_steps_.max() > 1, c.test_steps_
    passed = 0
    for t in range(60):
        u = c.act(obs)
        st = c.last_stats
        if st.planned_inputs is not None and c._last_S is not None:   # any plan: the delays' test implies the one step's
            U, S = st.planned_inputs.T, c._last_S
            assert not c._tube_kept(U, S, c.test_steps_) or c._tube_kept(U, S, 1)
        if (st.fallback == "nominal" and st.extra.get("tube_steps") == 0 and c._incremental_now()
                and c._last_S is not None):
            if c._tube_kept(U, S, c.test_steps_):
                assert c._one_step_safe(c.psi0_.value, U, S)
                passed += 1
            else:            # the standalone nominal layer: no prefix of the tube was feasible
                assert not _prefix_feasible(c, 1)
        obs, *_ = env.step(u)
    assert passed >= 1
    env.close()


def test_response_delays_count_the_steps_the_inputs_need_to_reach_each_row():
    from rkmpc_bench.controllers.rkmpc import response_delays

    # a chain x1 <- x2 <- x3 <- u: the input reaches x3 at once, x2 one step later, x1 two; x4 never
    A = np.zeros((4, 4))
    A[0, 1] = A[1, 2] = 1.0
    A[3, 3] = 0.9
    B = np.array([[0.0], [0.0], [1.0], [0.0]])
    np.testing.assert_array_equal(response_delays(A, B, np.eye(4), 6), [3, 2, 1, 1])
    np.testing.assert_array_equal(response_delays(A, B, -np.eye(4)[:2], 6), [3, 2])   # sign-free
    # a response that grows: reached at the first step above 10% of the horizon's largest
    A2, B2 = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])   # position <- velocity <- force
    R = [np.linalg.matrix_power(A2, k)[0] @ B2 for k in range(10)]
    want = 1 + next(k for k, r in enumerate(R) if abs(r[0]) >= 0.1 * max(abs(x[0]) for x in R))
    assert response_delays(A2, B2, np.array([[1.0, 0.0], [0.0, 1.0]]), 10).tolist() == [want, 1]


def test_response_delays_of_the_shipped_models():
    """The delays the README states (seed-0 data of the shipped configs): Duffing 2 on positions, 1 on velocities;
    the quadrotor under its speed limit 8 / 3 on x, y / z, 5 on vx, vy, 1 on vz (both sides of each box)."""
    from pathlib import Path
    from rkmpc_bench import load_config
    from rkmpc_bench.config import make_env
    from rkmpc_bench.runner import make_controller_for

    configs = Path(__file__).resolve().parents[1] / "configs"
    for name, scenario, want in (("recovery_auto.yaml", "case2", [2, 1, 2, 1]),
                                 ("recovery_auto_quadrotor.yaml", "waypoint", [8, 8, 3, 5, 5, 1] * 2)):
        exp = load_config(configs / name)
        sc = next(s for s in exp.scenarios if s.name == scenario)
        env = make_env(exp, sc)
        ds = collect(env, exp.data.trajectories, exp.data.steps, 0, reset_options=sc.reset_options(),
                     policy=exp.data.make_policy(env), action_scale=exp.data.action_scale)
        spec = next(c for c in exp.controllers if c.label == "rkmpc")   # the default: nominal_test_steps auto
        c = make_controller_for(spec, env).fit(ds)
        obs, _ = env.reset(seed=0, options=sc.reset_options())
        c.reset(obs, env.unwrapped.task)
        assert c.test_steps_.tolist() == want, (name, c.test_steps_)
        env.close()


def test_auto_test_steps_on_van_der_pol_are_the_one_step_test():
    """Van der Pol's bounds are on the state the input drives: every delay is 1, and the default "auto" plans as the
    one-step test (the default before it) does."""
    env, auto, obs = _vdp_setpoint()
    _, default, _ = _vdp_setpoint(nominal_test_steps=1)
    assert auto.nominal_test_steps == "auto"
    assert auto.test_steps_.tolist() == [1] * auto.task_.P.shape[0]
    for t in range(15):
        u, v = auto.act(obs), default.act(obs)
        np.testing.assert_array_equal(u, v)
        obs, *_ = env.step(u)
        auto.observe(obs)
        default.observe(obs)


def runner_plan_rows(t, stats, task):
    from rkmpc_bench.runner import _plan_rows
    return _plan_rows(t, stats, task)


def test_bad_parameters():
    for kw, field in [({"lipschitz": "upper", "tube": "lipschitz"}, "lipschitz"), ({"online": "yes"}, "online"),
                      ({"terminal": "ball"}, "terminal"), ({"fallback_layers": ["nope"]}, "fallback_layers"),
                      ({"ridge": "maybe"}, "ridge"), ({"lipschitz_factor": -1.0}, "lipschitz_factor")]:
        with pytest.raises(ValueError, match=field):
            RobustKoopmanMPC(**kw)
    with pytest.raises(ValueError, match="formulation"):
        RobustKoopmanMPC(formulation="dense")
    for kw in ({"lipschitz": "validated"}, {"lipschitz_factor": 3.0}, {"online_lipschitz": False}):
        key = next(iter(kw))
        with pytest.raises(ValueError, match=f"{key}: only the Lipschitz tube uses it"):
            RobustKoopmanMPC(**kw)                       # the calibrated default would silently ignore it
        RobustKoopmanMPC(tube="lipschitz", **kw)
    with pytest.raises(ValueError, match="terminal: 'ellipsoid' needs tube: lipschitz"):
        RobustKoopmanMPC(terminal="ellipsoid")          # the LMI certifies the set for the Lipschitz tube's L


def test_prediction_matrix_and_free_response_reproduce_the_model():
    from rkmpc_bench.koopman import free_response, prediction_matrix

    rng = np.random.default_rng(3)
    N, m, n, T = 5, 2, 2, 7
    A, B, E = rng.normal(size=(N, N)) * 0.5, rng.normal(size=(N, m)), np.vstack([np.eye(n), np.zeros((N - n, n))])
    psi0, U, eps = rng.normal(size=N), rng.normal(size=(m, T)), rng.normal(size=(n, T))
    traj = [psi0]
    for t in range(T):
        traj.append(A @ traj[-1] + B @ U[:, t] + E @ eps[:, t])
    S = np.column_stack(traj)
    G = prediction_matrix(A, B, T)
    free = free_response(A, E, psi0, eps)
    np.testing.assert_allclose((free.ravel(order="F") + G @ U.ravel(order="F")).reshape((N, T + 1), order="F"), S,
                               atol=1e-10)
    assert np.all(G[:N] == 0)                                  # Psi_0 does not depend on the inputs
    assert np.all(G[N:2 * N, m:] == 0)                         # causality: Psi_1 only depends on u_0


@pytest.mark.parametrize("tube", ["lipschitz", "conformal"])
@pytest.mark.parametrize("case", [1, 2])
def test_condensed_and_sparse_formulations_plan_the_same(case, tube):
    """Eliminating the surrogate states changes the problem's size, not its solution (same layers, same plans)."""
    env, ds, x0, tgt = _duffing(case)
    # the numeric layer (condensed data from numpy) and the two CVXPY formulations
    ctrls = [RobustKoopmanMPC(formulation=f, tube=tube).fit(ds) for f in ("condensed", "sparse", "numeric")]
    size = [c.problem_.size_metrics.num_scalar_variables for c in ctrls[:2]]
    assert size[0] < size[1] / 2
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    for c in ctrls:
        c.reset(obs, env.unwrapped.task)
    layers = set()
    for _ in range(20):
        uc, *others = (c.act(obs) for c in ctrls)
        sc = ctrls[0].last_stats
        layers.add(sc.fallback)
        for us, c in zip(others, ctrls[1:]):
            ss = c.last_stats
            assert sc.fallback == ss.fallback and sc.status == ss.status
            np.testing.assert_allclose(uc, us, atol=1e-4)
            if sc.planned_states is not None:
                np.testing.assert_allclose(sc.planned_states, ss.planned_states, atol=1e-3)
                np.testing.assert_allclose(sc.backoffs, ss.backoffs, atol=1e-3)
        obs, *_ = env.step(uc)
    assert "" in layers


def test_opposite_row_pairs_of_a_box():
    from rkmpc_bench.controllers.tube import opposite_row_pairs

    P, q = box_polytope([-3.0, -1.0, -np.inf], [0.75, 2.0, 4.0])
    i, k, w = opposite_row_pairs(P, q)
    assert list(zip(i, k)) == [(0, 3), (1, 4)]          # the third state has no lower bound
    np.testing.assert_allclose(w, [3.75, 3.0])
    assert opposite_row_pairs(np.zeros((0, 2)), np.zeros(0))[0].size == 0


@pytest.mark.parametrize("tube", ["lipschitz", "conformal"])
@pytest.mark.parametrize("case", [1, 2])
def test_tube_infeasibility_certificate_is_sound(case, tube):
    """Whenever the certificate skips the robust layer, the robust problem is infeasible (solved to check)."""
    from rkmpc_bench.controllers.mpc import solve_problem

    env, ds, x0, tgt = _duffing(case, max_force=2.0)
    wide = {"lipschitz": "scaled", "lipschitz_factor": 20.0} if tube == "lipschitz" else {}
    c = RobustKoopmanMPC(tube=tube, **wide).fit(ds)                        # a wide tube: certificates happen
    if tube == "conformal":   # (a calibrated tube cannot be widened by a parameter: its scores are scaled here)
        c.calibrated_tube_.scores_ = 100.0 * c.calibrated_tube_.scores_
        c.calibrated_tube_.first_step_threshold_ *= 100.0
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    certified = 0
    for _ in range(25):
        u = c.act(obs)
        psi = c.psi_
        if "" in c._tube_infeasible(psi):
            certified += 1
            status, _ = solve_problem(c.problem_, "CLARABEL", {})
            assert status in ("infeasible", "infeasible_inaccurate"), status
            assert c.last_stats.status == "infeasible" and c.last_stats.fallback != ""
        obs, *_ = env.step(u)
    assert certified > 0


def test_qp_layers_use_the_qp_solver():
    env, ds, x0, tgt = _duffing(2)
    # the Lipschitz tube's robust layer holds second-order cones; every layer of the calibrated tube is a QP
    lip = RobustKoopmanMPC(tube="lipschitz").fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})

    def solvers_of(ctrl):
        ctrl.reset(obs, env.unwrapped.task)
        ctrl.act(obs)     # sets the step's data
        out = {}
        for layer in ctrl.layers_:
            data, _ = ctrl.layer_data(layer)
            out[layer] = ctrl._layer_settings(isinstance(data, QPData)).name
            assert ctrl.solver_for(ctrl.layers_[layer].problem).name == out[layer]   # the CVXPY path's pick
        return out

    assert solvers_of(lip) == {"": "CLARABEL", "nominal": "DAQP", "soft": "DAQP"}
    assert set(solvers_of(RobustKoopmanMPC().fit(ds)).values()) == {"DAQP"}
    c = lip
    same = RobustKoopmanMPC(qp_solver=None, tube="lipschitz").fit(ds)
    assert set(solvers_of(same).values()) == {"CLARABEL"}
    with pytest.raises(ValueError, match="qp_solver"):
        RobustKoopmanMPC(qp_solver="NOPE")
    # the same answers: both controllers in closed loop take the same layers and inputs
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    for ctrl in (c, same):
        ctrl.reset(obs, env.unwrapped.task)
    for _ in range(15):
        u1, u2 = c.act(obs), same.act(obs)
        assert c.last_stats.fallback == same.last_stats.fallback
        np.testing.assert_allclose(u1, u2, atol=1e-4)
        obs, *_ = env.step(u1)


def test_update_time_is_measured_apart_from_the_plan(tiny_config, tmp_path):
    """The online learning of a step (refit, calibration) is timed apart from the latency: inside ``act`` when
    nothing called ``observe`` (0 at an episode's first step, > 0 after), around ``observe`` in the runner, whose
    steps then report no update inside ``act``; the runner tabulates it per step and per episode."""
    from rkmpc_bench import run_experiment
    from rkmpc_bench.config import parse_experiment

    env, ds, x0, tgt = _duffing(1)
    c = RobustKoopmanMPC().fit(ds)
    obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
    c.reset(obs, env.unwrapped.task)
    times = []
    for _ in range(5):
        u = c.act(obs)
        times.append(c.last_stats.update_time_s)
        obs, *_ = env.step(u)
    assert times[0] == 0.0 and all(t > 0 for t in times[1:])
    tiny_config["controllers"] = [{"name": "rkmpc"}]
    tiny_config["episode_steps"] = 6
    res = run_experiment(parse_experiment(tiny_config), output_dir=tmp_path / "out", progress=False, certify=False)
    acted = res.steps[res.steps["wall_time_s"].notna()]
    assert (acted.loc[acted.t == 0, "update_time_s"] == 0).all() and (acted.loc[acted.t > 0, "update_time_s"] > 0).all()
    assert (acted["cpu_time_s"] > 0).all()
    ep = res.episodes.iloc[0]
    assert ep["cycle_time_mean_s"] > ep["wall_time_mean_s"] and ep["deadline_miss_rate"] == 0.0
    assert (res.episodes["update_time_mean_s"] > 0).all()


@pytest.mark.parametrize("tube", ["conformal", "lipschitz"])
def test_observe_then_act_gives_the_inputs_of_act_alone(tube):
    """The update split (``observe`` after ``env.step``, then ``act``) changes when the learning is timed, not
    what is learnt: the inputs equal those of a loop that only calls ``act`` bit for bit; acting on another
    observation than the one observed is an error, not a second update."""
    env, ds, x0, tgt = _duffing(1)
    runs = []
    for split in (False, True):
        c = RobustKoopmanMPC(tube=tube).fit(ds)
        obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
        c.reset(obs, env.unwrapped.task)
        us = []
        for t in range(12):
            if split and t:
                c.observe(obs)
            u = c.act(obs)
            assert not split or t == 0 or c.last_stats.update_time_s == 0.0
            us.append(np.array(u))
            obs, *_ = env.step(u)
        runs.append(np.array(us))
    np.testing.assert_array_equal(runs[0], runs[1])
    c.observe(obs)
    with pytest.raises(RuntimeError, match="after observe"):
        c.act(obs + 0.1)


def test_robust_layer_is_factorised_in_the_update_and_solved_in_the_act(monkeypatch):
    """``observe`` sets the robust layer's DAQP model up with its matrix (``Solver.prepare``), so the act's solve
    only passes the right sides ('prepared'); the inputs and layers are those of solves set up in the act
    (prepare a no-op; bit for bit on the suite's reduced checks, here to 1e-9). With ``reuse`` (one model, warm
    started) the same layers act and the inputs agree to DAQP's tolerance."""
    from rkmpc_bench.controllers.solvers import DAQPSolver, Solver

    env, ds, x0, tgt = _duffing(2)

    def loop(**kw):
        c = RobustKoopmanMPC(**kw).fit(ds)
        paths = []
        c.on_solve = lambda key, settings, res, wall: paths.append((key, res.info.get("path")))
        obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
        c.reset(obs, env.unwrapped.task)
        us, layers = [], []
        for t in range(20):
            if t:
                c.observe(obs)
            u = c.act(obs)
            us.append(np.array(u))
            layers.append(c.last_stats.fallback)
            obs, *_ = env.step(u)
        return np.array(us), layers, paths

    us, layers, paths = loop()
    robust = [p for key, p in paths if key == ""]
    assert robust[0] == "solve" and robust[1:] and all(p == "prepared" for p in robust[1:])
    warm_us, warm_layers, warm_paths = loop(qp_solver={"name": "DAQP", "reuse": True})
    assert warm_layers == layers and "prepared" in {p for key, p in warm_paths if key == ""}
    np.testing.assert_allclose(warm_us, us, rtol=0, atol=1e-6)
    monkeypatch.setattr(DAQPSolver, "prepare", Solver.prepare)
    cold_us, cold_layers, cold_paths = loop()
    assert cold_layers == layers and all(p == "solve" for _, p in cold_paths)
    np.testing.assert_allclose(cold_us, us, rtol=0, atol=1e-9)


def test_shifted_tube_layer_keeps_the_previous_plan_while_its_next_state_keeps_the_tube():
    """Item 7's ``shifted-tube``: with neither the tube nor the untightened constraints feasible under the model,
    the previous plan's next input acts if the one-step tube keeps its next state safe; else ``soft`` answers."""
    env, ds, x0, tgt = _duffing(2, seed=2, max_force=2.0)     # duffing_stress's weak_actuator, data seed 2
    assert RobustKoopmanMPC().fallback_layers == ("tube-prefix", "nominal", "shifted-tube", "soft")
    assert RobustKoopmanMPC(tube="lipschitz").fallback_layers == ("nominal", "soft")
    with pytest.raises(ValueError, match="fallback_layers"):
        RobustKoopmanMPC(fallback_layers=("shifted",))
    kinds = {}
    for layers in (None, ("tube-prefix", "nominal", "soft")):
        c = RobustKoopmanMPC(fallback_layers=layers).fit(ds)
        assert "shifted-tube" not in c.layers_          # nothing to build or solve for it
        obs, _ = env.reset(options={"initial_state": x0, "target": tgt})
        c.reset(obs, env.unwrapped.task)
        seen = []
        for _ in range(12):
            plan, age = (None, 0) if c.plan_ is None else (c.plan_.copy(), c.plan_age_)
            u = c.act(obs)
            kind = c.last_stats.fallback
            seen.append(kind)
            if kind == "shifted-tube":
                assert np.array_equal(u, plan[:, age + 1])             # the shifted plan's next input
                psi = c.psi_                                            # and the one-step tube keeps its next state
                psi1 = c._A_full() @ psi + c._B_full() @ u + c.model_.E_ @ c.eps_sur_.value[:, 0]
                assert c._one_step_safe(psi, u[:, None], np.column_stack([psi, psi1]))
                assert c.last_stats.extra["certified"] is False
            obs, *_ = env.step(u)
        kinds[layers] = seen
    assert "shifted-tube" in kinds[None]
    first = kinds[None].index("shifted-tube")
    assert kinds[None][:first] == kinds[("tube-prefix", "nominal", "soft")][:first]   # the same until then
    assert kinds[("tube-prefix", "nominal", "soft")][first] == "soft"                 # where soft answered before
