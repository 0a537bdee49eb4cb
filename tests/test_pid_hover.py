"""Tests of the classical PID hover controller and the exploration policy built on it."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")

from rkmpc_bench import Controller  # noqa: E402
from rkmpc_bench.controllers.pid_hover import PIDHover  # noqa: E402
from rkmpc_bench.controllers.registry import resolve_controller  # noqa: E402
from rkmpc_bench.data import collect  # noqa: E402
from rkmpc_bench.envs import quadrotor as quad  # noqa: E402
from rkmpc_bench.envs.quadrotor import QuadrotorEnv  # noqa: E402

from _helpers_pid_hover import HoverExploration, make_hover_exploration, perturbed_policy  # noqa: E402


def fly(env, controller, steps, options=None):
    """Close the loop; return the observations (steps + 1, 12), actions and infos."""
    obs, info = env.reset(options=options)
    controller.reset(obs, env.task)
    states, actions, infos = [obs], [], [info]
    for _ in range(steps):
        u = controller.act(obs)
        actions.append(u)
        obs, _, terminated, truncated, info = env.step(u)
        states.append(obs)
        infos.append(info)
        assert not terminated
    return np.array(states, dtype=float), np.array(actions), infos


@pytest.fixture
def env():
    e = QuadrotorEnv()
    yield e
    e.close()


def test_registered_and_a_controller():
    assert resolve_controller("pid-hover") is PIDHover
    c = PIDHover()
    assert isinstance(c, Controller) and c.name == "pid-hover"
    assert c.fit(None) is c


def test_defaults_match_the_env_parameters():
    c = PIDHover()
    assert (c.mass, c.arm, c.kf, c.km, c.gravity) == (quad.MASS, quad.ARM, quad.KF, quad.KM, quad.GRAVITY)
    np.testing.assert_array_equal(c.inertia, quad.INERTIA)
    assert c.hover_rpm == pytest.approx(quad.HOVER_RPM, rel=1e-12)
    assert c.max_rpm == pytest.approx(quad.MAX_RPM, rel=1e-12)


def test_flies_the_paper_waypoint_and_holds_it(env):
    states, actions, infos = fly(env, PIDHover(), 300)  # 15 s
    err = np.linalg.norm(states[:, :3] - [5.0, 5.0, 70.0], axis=1)
    assert np.all(err[200:] < 0.3)  # within 0.3 m from 10 s on
    assert err[-1] < 0.05
    assert max(info["constraint_violation"] for info in infos) <= 0.0  # inside the region
    assert np.max(np.abs(states[:, 3:5])) < 0.5  # upright
    assert np.all(np.abs(actions) <= 1.0)
    assert not any(info.get("action_clipped", False) for info in infos)


def test_last_stats_and_action_shape(env):
    obs, _ = env.reset()
    c = PIDHover()
    c.reset(obs, env.task)
    u = c.act(obs)
    assert u.shape == (4,) and u.dtype == np.float64
    assert c.last_stats.status == "optimal" and c.last_stats.solver_time_s == 0.0


def test_at_the_target_it_commands_hover(env):
    obs, _ = env.reset(options={"target_position": [0.0, 0.0, 60.0]})
    c = PIDHover()
    c.reset(obs, env.task)
    np.testing.assert_allclose(c.act(obs), 0.0, atol=1e-12)


def test_mixer_signs_follow_the_motor_table():
    c = PIDHover()
    hover = c.mass * c.gravity
    roll = c._mix(hover, np.array([1e-5, 0.0, 0.0]))
    pitch = c._mix(hover, np.array([0.0, 1e-5, 0.0]))
    yaw = c._mix(hover, np.array([0.0, 0.0, 1e-6]))
    np.testing.assert_array_equal(np.sign(roll), [-1, -1, 1, 1])
    np.testing.assert_array_equal(np.sign(pitch), [-1, 1, 1, -1])
    np.testing.assert_array_equal(np.sign(yaw), [-1, 1, -1, 1])


def test_tracks_a_yaw_target_and_recovers_from_a_tilted_start(env):
    start = np.zeros(12)
    start[:6] = (0.0, 0.0, 60.0, 0.5, -0.4, 2.0)
    start[6:] = (1.0, -1.0, 0.5, 3.0, -2.0, 1.0)
    target = np.zeros(12)
    target[:3], target[5] = (2.0, -1.0, 62.0), 1.0
    states, _, _ = fly(env, PIDHover(), 300, options={"initial_state": start, "target": target})
    np.testing.assert_allclose(states[-1, :3], target[:3], atol=0.05)
    assert states[-1, 5] == pytest.approx(1.0, abs=0.02)
    assert np.max(np.abs(states[-1, 9:])) < 0.05


def test_integral_removes_an_altitude_offset_from_a_mass_mismatch(env):
    # The controller believes the drone 3 % lighter than it is (and the env's hover rpm).
    wrong = dict(mass=0.97 * quad.MASS, hover_rpm=quad.HOVER_RPM)
    options = {"target_position": [0.0, 0.0, 61.0]}
    with_i, _, _ = fly(env, PIDHover(**wrong), 400, options=options)
    without_i, _, _ = fly(env, PIDHover(ki_z=0.0, **wrong), 400, options=options)
    assert abs(without_i[-1, 2] - 61.0) > 0.05
    assert abs(with_i[-1, 2] - 61.0) < 0.01


def test_other_authority():
    env_w = QuadrotorEnv(authority=0.05)  # +-5 % rpm: slower, but it still gets there
    states, _, _ = fly(env_w, PIDHover(authority=0.05), 400)
    env_w.close()
    assert np.linalg.norm(states[-1, :3] - [5.0, 5.0, 70.0]) < 0.3


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        PIDHover().act(np.zeros(12))


def test_reset_rejects_a_task_of_another_shape():
    from rkmpc_bench.envs import DuffingEnv

    with pytest.raises(ValueError, match="task"):
        PIDHover().validate(DuffingEnv().task)
    with pytest.raises(ValueError, match="task"):
        PIDHover().reset(np.zeros(2), DuffingEnv().task)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"kp_xy": -1.0}, "kp_xy"),
        ({"kv_z": np.nan}, "kv_z"),
        ({"max_tilt": 2.0}, "max_tilt"),
        ({"mass": 0.0}, "mass"),
        ({"authority": 1.5}, "authority"),
        ({"inertia": (1e-5, 1e-5)}, "inertia"),
        ({"hover_rpm": -1.0}, "hover_rpm"),
    ],
)
def test_bad_parameters_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PIDHover(**kwargs)


# ------------------------------------------------------------- exploration


def test_perturbed_policy_adds_bounded_noise(env):
    obs, _ = env.reset()
    c = PIDHover()
    c.reset(obs, env.task)
    base = c.act(obs)
    policy = perturbed_policy(c, 0.3)
    assert isinstance(policy, HoverExploration)
    rng = np.random.default_rng(0)
    draws = np.array([policy(obs, rng) for _ in range(2000)])
    assert np.all(draws >= -1.0) and np.all(draws <= 1.0)
    assert np.all(np.abs(draws - base) <= 0.3 + 1e-12)
    np.testing.assert_allclose(draws.mean(axis=0), base, atol=0.03)
    assert perturbed_policy(c, 0.0)(obs, rng) == pytest.approx(base)
    a = perturbed_policy(c, 0.3)(obs, np.random.default_rng(5))
    b = perturbed_policy(c, 0.3)(obs, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scale", [-0.1, 2.5, np.nan])
def test_perturbed_policy_rejects_bad_scales(scale):
    with pytest.raises(ValueError, match="scale"):
        perturbed_policy(PIDHover(), scale)


def test_hover_exploration_collects_upright_data(env):
    env.reset()
    policy = make_hover_exploration(env.task, 0.1)
    assert policy.controller.ki_z == 0.0  # memoryless between resets (collect resets it per trajectory)
    data = collect(env, 5, 40, seed=0, policy=policy)
    assert data.n_transitions == 200
    states = np.concatenate([tr.states for tr in data.trajectories])
    assert np.max(np.abs(states[:, 3:5])) < 0.6
    assert np.all(states[:, 2] > 55.0)
    # Same seed, same data.
    again = collect(env, 5, 40, seed=0, policy=make_hover_exploration(env.task, 0.1))
    np.testing.assert_array_equal(again.trajectories[3].states, data.trajectories[3].states)


def test_hover_exploration_reset_follows_a_new_target(env):
    env.reset()
    policy = make_hover_exploration(env.task, 0.0, ki_z=0.5)
    obs, _ = env.reset(options={"target_position": [0.0, 0.0, 60.0]})
    policy.reset(obs, env.task)
    np.testing.assert_allclose(policy(obs, np.random.default_rng(0)), 0.0, atol=1e-12)
    assert math.isclose(policy.controller.ki_z, 0.5)
