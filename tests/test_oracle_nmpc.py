"""Oracle NMPC (``oracle-nmpc``): the true-model yardstick on the Duffing scenarios."""
from __future__ import annotations

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import rkmpc_bench  # noqa: F401  (registers the envs)
from rkmpc_bench import load_config
from rkmpc_bench.controllers.oracle_nmpc import OracleNMPC
from rkmpc_bench.controllers.registry import make_controller, resolve_controller
from rkmpc_bench.data import Dataset, Trajectory
from rkmpc_bench import Task, box_polytope
from rkmpc_bench import TrueModel
from rkmpc_bench.true_model import true_model_of

ENV_ID = "rkmpc_bench/Duffing-v0"
T = 10


def _scenario(config: str, name: str):
    exp = load_config(config)
    sc = next(s for s in exp.scenarios if s.name == name)
    return list(sc.initial_state), list(sc.target), {**exp.env.kwargs, **sc.env_kwargs}


def _minimal_dataset(task) -> Dataset:
    """What ``fit`` needs: a dataset carrying the task (the oracle ignores the data)."""
    return Dataset((Trajectory(np.zeros((2, task.n)), np.zeros((1, task.m))),), task)


def _oracle(env, x0, target, **kw):
    """An oracle fitted for ``env``; the env is reset to ``x0``/``target``; returns (controller, obs, task)."""
    obs, _ = env.reset(options={"initial_state": x0, "target": target})
    task = env.unwrapped.task
    c = OracleNMPC(**kw)
    c.set_true_model(true_model_of(env))
    assert c.fit(_minimal_dataset(task)) is c
    c.reset(obs, task)
    return c, obs, task


def _closed_loop(env, c, obs, steps):
    """States x_0..x_steps (true), the StepStats of every step and the applied actions."""
    xs, stats, us = [np.asarray(obs, dtype=float)], [], []
    x = obs
    for _ in range(steps):
        u = c.act(x)
        stats.append(c.last_stats)
        us.append(u)
        x, _, terminated, _, info = env.step(u)
        xs.append(np.asarray(info["state"], dtype=float))
        assert not terminated
    return np.array(xs), stats, np.array(us)


def _least_violation(env, x0, steps=20) -> float:
    """``min_u max_{t=1..steps} max_i (P x_t - q)_i`` under the true model and the action box (min-max NLP)."""
    model, task = true_model_of(env), env.unwrapped.task
    n, m = model.n, model.m
    U, X, r = ca.SX.sym("U", m, steps), ca.SX.sym("X", n, steps), ca.SX.sym("r")
    gaps, prev = [], ca.DM(x0)
    for t in range(steps):
        gaps.append(X[:, t] - model.step_casadi(prev, U[:, t], ca.DM(model.stage_parameters(t))))
        prev = X[:, t]
    cons = [ca.mtimes(ca.DM(task.P), X[:, t]) - ca.DM(task.q) - r for t in range(steps)]
    solver = ca.nlpsol("least_violation", "ipopt", {"x": ca.vertcat(ca.vec(U), ca.vec(X), r), "f": r,
                                                    "g": ca.vertcat(*gaps, *cons)},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-9})
    Xg = model.rollout(x0, np.zeros((steps, m)))[1:]
    r0 = max(task.constraint_violation(x) for x in Xg)
    n_dyn, n_con = n * steps, task.P.shape[0] * steps
    res = solver(x0=np.concatenate([np.zeros(m * steps), Xg.ravel(), [r0]]),
                 lbx=np.concatenate([np.tile(model.action_low, steps), np.full(n * steps + 1, -np.inf)]),
                 ubx=np.concatenate([np.tile(model.action_high, steps), np.full(n * steps + 1, np.inf)]),
                 lbg=np.concatenate([np.zeros(n_dyn), np.full(n_con, -np.inf)]), ubg=np.zeros(n_dyn + n_con))
    assert solver.stats()["success"]
    U_opt = np.asarray(res["x"][:m * steps]).reshape(steps, m)
    return max(task.constraint_violation(x) for x in model.rollout(x0, U_opt)[1:])  # checked on the rollout


# ------------------------------------------------------------------ contract
def test_registry_and_privileged_contract():
    assert resolve_controller("oracle-nmpc") is OracleNMPC
    c = make_controller("oracle-nmpc", {"horizon": 8},
                        defaults={"d_x": 3, "d_u": 3, "horizon": 10, "Q": [1.0, 1.0], "R": 0.01})
    assert isinstance(c, OracleNMPC) and c.horizon == 8 and c.Q == [1.0, 1.0]
    assert OracleNMPC.privileged is True and c.run_info()["privileged"] is True
    env = gym.make(ENV_ID)
    obs, _ = env.reset()
    task = env.unwrapped.task
    with pytest.raises(RuntimeError, match="set_true_model"):
        OracleNMPC().fit(_minimal_dataset(task))
    with pytest.raises(RuntimeError, match="set_true_model"):
        OracleNMPC().reset(obs, task)
    with pytest.raises(RuntimeError, match="set_true_model"):
        OracleNMPC().act(obs)
    c = OracleNMPC()
    c.set_true_model(true_model_of(env))
    with pytest.raises(RuntimeError, match="reset"):
        c.act(obs)


@pytest.mark.parametrize("kwargs, field", [
    ({"horizon": 0}, "horizon"), ({"horizon": 2.5}, "horizon"), ({"Q": "big"}, "Q"), ({"R": [[[1.0]]]}, "R"),
    ({"slack_penalty": 0.0}, "slack_penalty"), ({"slack_penalty": float("inf")}, "slack_penalty"),
    ({"max_iter": 0}, "max_iter"), ({"tol": -1e-8}, "tol"), ({"warm_start_duals": "yes"}, "warm_start_duals"),
    ({"max_cpu_time": 0}, "max_cpu_time"), ({"ipopt_options": ["tol"]}, "ipopt_options"),
])
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        OracleNMPC(**kwargs)


def test_validate_and_model_checks():
    env = gym.make(ENV_ID)
    env.reset()
    task = env.unwrapped.task
    with pytest.raises(ValueError, match="Q"):
        OracleNMPC(Q=[1.0, 2.0, 3.0]).validate(task)
    with pytest.raises(ValueError, match="R"):
        OracleNMPC(R=-1.0).validate(task)
    with pytest.raises(ValueError, match="model"):
        OracleNMPC().set_true_model(object())


# ------------------------------------------------------------------ closed loops
@pytest.mark.parametrize("config, name", [
    ("duffing_paper", "case2"), ("duffing_stress", "weak_actuator"),
    ("duffing_stress", "tight_box"), ("duffing_stress", "target_near"),
])
def test_closed_loop_is_safe_and_reaches_the_target(config, name):
    x0, target, env_kwargs = _scenario(config, name)
    env = gym.make(ENV_ID, **env_kwargs)
    c, obs, task = _oracle(env, x0, target)
    xs, stats, us = _closed_loop(env, c, obs, 80)
    worst = max(task.constraint_violation(x) for x in xs)
    assert worst <= 1e-6, (name, worst)  # measured: <= 0 to 1e-9 (IPOPT relaxes no bound)
    assert np.linalg.norm(xs[-1] - task.target) <= 0.05, (name, xs[-1])
    assert all(s.status == "optimal" and s.fallback == "" for s in stats), name
    n_s = task.P.shape[0]
    for s in stats:
        assert s.planned_states.shape == (T + 1, task.n) and s.planned_inputs.shape == (T, task.m)
        assert s.backoffs.shape == (T + 1, n_s) and not np.any(s.backoffs)
        assert np.isfinite(s.solver_time_s) and 0.0 < s.solver_time_s < 5.0
        assert s.extra["slack"] == 0.0
    assert np.all(np.abs(us) <= 1.0)
    info = c.run_info()
    assert info["hard_steps"] == 80 and info["soft_steps"] == 0
    assert info["max_state_multiplier"] < c.slack_penalty  # the L1 penalty would be exact


def test_plunge_violates_about_the_least_achievable_and_uses_the_soft_layer():
    x0, target, env_kwargs = _scenario("duffing_stress", "plunge")
    env = gym.make(ENV_ID, **env_kwargs)
    least = _least_violation(env, x0)
    assert 0.45 < least < 0.53, least  # the scenario's own floor, ~+0.49
    c, obs, task = _oracle(env, x0, target)
    xs, stats, _ = _closed_loop(env, c, obs, 80)
    worst = max(task.constraint_violation(x) for x in xs)
    assert least - 1e-6 <= worst <= 1.1 * least, (worst, least)
    assert np.linalg.norm(xs[-1] - task.target) <= 0.05
    soft = [s for s in stats if s.fallback == "soft"]
    assert soft and stats[0].fallback == "soft" and c.run_info()["soft_steps"] == len(soft)
    for s in soft:
        assert s.status != "optimal" and s.extra["hard_status"] == s.status
        assert s.extra["soft_status"] in ("optimal", "optimal_inaccurate")
        slacks = s.extra["slacks"]
        assert slacks.shape == (T, task.P.shape[0]) and np.all(slacks >= 0)
        # the recorded slack is the plan's own violation of the state constraints (steps 1..T)
        plan_violation = np.maximum(s.planned_states[1:] @ task.P.T - task.q, 0.0)
        np.testing.assert_allclose(slacks, plan_violation, atol=1e-6)
        assert s.extra["slack"] == pytest.approx(slacks.sum()) and s.extra["slack_max"] == pytest.approx(slacks.max())
    assert stats[0].status == "infeasible" and stats[0].extra["slack"] > 0.1
    assert all(s.fallback == "" for s in stats[len(soft):])  # once past the rebound, the hard problem solves


# ------------------------------------------------------------------ the plan
def test_plan_matches_the_model_rollout_and_the_cost():
    x0, target, env_kwargs = _scenario("duffing_paper", "case1")
    env = gym.make(ENV_ID, **env_kwargs)
    c, obs, task = _oracle(env, x0, target)
    model = true_model_of(env)
    x = obs
    for k in range(12):
        u = c.act(x)
        s = c.last_stats
        np.testing.assert_allclose(model.rollout(x, s.planned_inputs, k0=k), s.planned_states, atol=1e-6)
        assert np.all(s.planned_inputs >= -1.0) and np.all(s.planned_inputs <= 1.0)
        # the nominal MPC's cost (7): Q on x_1..x_T vs the target, R on u_0..u_{T-1} (towards 0)
        cost = np.sum((s.planned_states[1:] - task.target) ** 2) + 0.01 * np.sum(s.planned_inputs ** 2)
        assert s.objective == pytest.approx(cost, rel=1e-6, abs=1e-9)
        np.testing.assert_array_equal(u, s.planned_inputs[0])
        x, *_ = env.step(u)


def test_time_varying_stage_parameters_are_used_per_step():
    x0, target, _ = _scenario("duffing_paper", "case1")
    env = gym.make(ENV_ID, input_disturbance={"value": 2.0, "start": 0.5},
                   parameter_drift={"param": "a", "value": 0.5, "start": 1.0, "duration": 1.0})
    c, obs, task = _oracle(env, x0, target)
    model = true_model_of(env)
    x = obs
    for k in range(25):
        u = c.act(x)
        s = c.last_stats
        np.testing.assert_allclose(model.rollout(x, s.planned_inputs, k0=k), s.planned_states, atol=1e-6)
        if k == 0:
            # the same inputs under the step-0 parameters held: far from the plan (the schedule matters)
            p0, held = model.stage_parameters(0), [np.asarray(x, dtype=float)]
            for uk in s.planned_inputs:
                z = held[-1]
                for _ in range(model.substeps):
                    z = model.substep(z, uk, p0)
                held.append(z)
            assert np.abs(np.array(held) - s.planned_states).max() > 1e-2
        x, _, _, _, info = env.step(u)
        # no noise: the plan's first step is where the env goes
        np.testing.assert_allclose(s.planned_states[1], info["state"], atol=1e-6)


def test_dual_warm_start_does_not_change_the_answer():
    x0, target, env_kwargs = _scenario("duffing_stress", "tight_box")
    runs = []
    for warm in (True, False):
        env = gym.make(ENV_ID, **env_kwargs)
        c, obs, _ = _oracle(env, x0, target, warm_start_duals=warm)
        runs.append(_closed_loop(env, c, obs, 10)[2])
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-5)


# ------------------------------------------------------------------ failures
def test_soft_layer_is_exact_when_the_hard_problem_is_feasible(monkeypatch):
    x0, target, env_kwargs = _scenario("duffing_stress", "tight_box")
    env = gym.make(ENV_ID, **env_kwargs)
    ref, obs, _ = _oracle(env, x0, target)
    c, obs2, _ = _oracle(gym.make(ENV_ID, **env_kwargs), x0, target)
    solve = c._solve

    def hard_fails(layer, *args):
        return ("max_iter", 1e-3, None) if layer is c.hard_ else solve(layer, *args)

    monkeypatch.setattr(c, "_solve", hard_fails)
    for _ in range(3):
        u_ref, u = ref.act(obs), c.act(obs2)
        s = c.last_stats
        assert s.fallback == "soft" and s.status == "max_iter" and s.extra["hard_status"] == "max_iter"
        assert s.extra["slack"] < 1e-6
        assert s.solver_time_s > 1e-3
        np.testing.assert_allclose(u, u_ref, atol=1e-5)
        np.testing.assert_allclose(s.planned_states, ref.last_stats.planned_states, atol=1e-4)
        obs, *_ = env.step(u_ref)
        obs2 = obs
    assert c.run_info()["soft_steps"] == 3


def test_failing_solver_never_raises_and_falls_back():
    x0, target, env_kwargs = _scenario("duffing_paper", "case2")
    env = gym.make(ENV_ID, **env_kwargs)
    c, obs, _ = _oracle(env, x0, target)
    u = c.act(obs)
    plan_u = c.last_stats.planned_inputs.copy()
    obs, *_ = env.step(u)

    def broken(**kwargs):
        raise RuntimeError("IPOPT crashed")

    for layer in (c.hard_, c.soft_):
        layer.cold = layer.warm = broken
    kinds = []
    for t in range(1, 13):
        u = c.act(obs)
        s = c.last_stats
        kinds.append(s.fallback)
        assert s.status.startswith("solver_error") and np.isnan(s.objective) and s.planned_states is None
        if s.fallback == "shifted":
            np.testing.assert_array_equal(u, plan_u[t])
        else:
            np.testing.assert_array_equal(u, [0.0])  # the Chebyshev centre of |u| <= 1
        obs, *_ = env.step(u)
    assert kinds == ["shifted"] * (T - 1) + ["default"] * 3
    info = c.run_info()
    assert info["shifted_steps"] == T - 1 and info["default_steps"] == 3


def test_nonfinite_observation_does_not_raise():
    x0, target, env_kwargs = _scenario("duffing_paper", "case1")
    env = gym.make(ENV_ID, **env_kwargs)
    c, obs, _ = _oracle(env, x0, target)
    u = c.act(np.array([np.nan, 0.0]))
    assert c.last_stats.fallback == "default" and c.last_stats.status == "nonfinite_state"
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


# ------------------------------------------------------------------ a general input set
def test_general_input_rows_and_bounds_on_a_two_input_model():
    """Double integrator with two inputs: rows on one input become bounds, ``u_1 + u_2 <= 0.5`` stays a constraint."""
    h = 0.05

    def f(x, u, p):
        return x + h * np.array([x[1], u[0] + u[1] + p[0]])

    def f_ca(x, u, p):
        return x + h * ca.vertcat(x[1], u[0] + u[1] + p[0])

    model = TrueModel(n=2, m=2, dt=0.1, substeps=2, substep=f, substep_casadi=f_ca,
                      stage_parameters=lambda k: np.zeros(1), action_low=-np.ones(2), action_high=np.ones(2))
    P, q = box_polytope([-2.0, -1.0], [2.0, 1.0])
    H = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 2.0], [0.0, -1.0]])
    g = np.array([0.5, 0.5, 1.0, 1.0, 1.0, 1.0])           # u_2 <= 0.5 from the row (0, 2)
    task = Task(P=P, q=q, H=H, g=g, target=np.array([1.5, 0.0]), dt=0.1,
                state_names=("p", "v"), input_names=("u1", "u2"))
    c = OracleNMPC(horizon=8, R=0.001)
    c.set_true_model(model)
    c.fit(_minimal_dataset(task))
    c.reset(np.zeros(2), task)
    u = c.act(np.zeros(2))
    s = c.last_stats
    assert s.status == "optimal"
    U = s.planned_inputs
    assert np.all(U @ H.T <= g + 1e-7)
    assert U[0].sum() == pytest.approx(0.5, abs=1e-6)  # accelerating towards the target at the limit
    np.testing.assert_allclose(model.rollout(np.zeros(2), U), s.planned_states, atol=1e-6)
    assert task.contains_input(u)


# ------------------------------------------------------------------ the quadrotor
def test_quadrotor_oracle_plans_on_the_rigid_body_and_flies_towards_the_waypoint():
    """On the quadrotor (12 states, 4 motors, 12 substeps per control step) the oracle's plan is the
    rigid-body model's roll of its inputs, pybullet follows its first steps, and it climbs towards the waypoint.

    The shipped quadrotor configs run it with horizon 15 (``results/quadrotor_waypoint_more_data``); a
    horizon of 5 keeps this test short. Its cost is the configs' (Q on position, angles, velocities, rates).
    """
    exp = load_config("quadrotor_waypoint_more_data")
    sc = exp.scenarios[0]
    env = gym.make("rkmpc_bench/Quadrotor-v0")
    Q = [1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
    c, obs, task = _oracle(env, list(sc.initial_state), list(sc.target), horizon=5, Q=Q, R=0.1)
    model = true_model_of(env)
    x = np.asarray(obs, dtype=float)
    for k in range(6):
        u = c.act(x)
        s = c.last_stats
        assert s.status == "optimal" and s.fallback == "", (k, s.status)
        assert s.planned_states.shape == (6, 12) and s.planned_inputs.shape == (5, 4)
        assert np.all(np.abs(s.planned_inputs) <= 1.0 + 1e-9)
        np.testing.assert_allclose(model.rollout(x, s.planned_inputs, k0=k), s.planned_states, atol=1e-6)
        _, _, terminated, _, info = env.step(u)
        assert not terminated
        x_next = np.asarray(info["state"], dtype=float)
        np.testing.assert_allclose(x_next, s.planned_states[1], atol=1e-8)  # the rigid body is pybullet's
        x = x_next
    assert x[2] > sc.initial_state[2] and x[0] > 0.0 and x[1] > 0.0  # climbing towards (5, 5, 70)
    assert c.run_info()["hard_steps"] == 6
