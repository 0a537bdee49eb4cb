"""Tests of the pybullet Crazyflie environment (Sec. IV-B of the paper)."""
from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

pytest.importorskip("pybullet")

from rkmpc_bench.envs import register_envs  # noqa: E402
from rkmpc_bench.envs import quadrotor as quad  # noqa: E402
from rkmpc_bench.envs.quadrotor import QuadrotorEnv  # noqa: E402
from rkmpc_bench import Task, box_polytope  # noqa: E402

ENV_ID = "rkmpc_bench/Quadrotor-v0"
G = quad.GRAVITY
D = quad.ARM / math.sqrt(2.0)


def hover_state(x=0.0, y=0.0, z=60.0):
    s = np.zeros(12)
    s[:3] = (x, y, z)
    return s


@pytest.fixture
def env():
    e = QuadrotorEnv()
    yield e
    e.close()


# -------------------------------------------------------------- parameters


def test_published_parameters_and_derived_rpms():
    assert (quad.MASS, quad.ARM, quad.KF, quad.KM) == (0.027, 0.0397, 3.16e-10, 7.94e-12)
    assert quad.INERTIA == (1.4e-5, 1.4e-5, 2.17e-5)
    assert quad.GRAVITY == 9.81 and quad.THRUST_TO_WEIGHT == 2.25
    assert quad.HOVER_RPM == pytest.approx(math.sqrt(0.027 * 9.81 / (4 * 3.16e-10)))
    assert quad.HOVER_RPM == pytest.approx(14476, abs=1)  # 14,468 with g = 9.8
    assert quad.MAX_RPM == pytest.approx(1.5 * quad.HOVER_RPM)
    assert quad.MAX_RPM == pytest.approx(21714, abs=1)
    np.testing.assert_allclose(np.abs(quad.ROTOR_POSITIONS)[:, :2], D)


def test_urdf_matches_the_constants():
    root = ET.parse(quad.URDF_PATH).getroot()
    links = root.findall("link")
    assert len(links) == 1 and not root.findall("joint")
    inertial = links[0].find("inertial")
    assert float(inertial.find("mass").get("value")) == quad.MASS
    inertia = inertial.find("inertia")
    assert tuple(float(inertia.get(k)) for k in ("ixx", "iyy", "izz")) == quad.INERTIA
    assert all(float(inertia.get(k)) == 0.0 for k in ("ixy", "ixz", "iyz"))
    assert inertial.find("origin").get("xyz").split() == ["0", "0", "0"]


# ------------------------------------------------------------------ physics


def test_hover_rpm_holds_altitude(env):
    obs, _ = env.reset()
    for _ in range(20):  # 1 s
        obs, _, terminated, _, info = env.step(np.zeros(4))
        assert not terminated
    np.testing.assert_allclose(info["rpm"], quad.HOVER_RPM)
    assert np.max(np.abs(obs[:3] - [0.0, 0.0, 60.0])) < 0.01
    assert np.max(np.abs(obs[3:])) < 1e-6


def test_motors_off_is_free_fall_at_g():
    env = QuadrotorEnv(authority=1.0)
    env.reset()
    z0 = 60.0
    for k in range(1, 21):
        obs, _, terminated, _, info = env.step(-np.ones(4))
        t = k * env.dt
        np.testing.assert_array_equal(info["rpm"], 0.0)
        drop = 0.5 * G * t**2
        if t >= 0.5:  # the integrator's lag, g h t / 2, is then under 1 % of the drop
            assert obs[2] == pytest.approx(z0 - drop, rel=0, abs=0.02 * drop)
        # pybullet's semi-implicit Euler after n steps of h: drop = g h^2 n (n + 1) / 2.
        n, h = 12 * k, 1.0 / 240.0
        assert obs[2] == pytest.approx(z0 - G * h * h * n * (n + 1) / 2, abs=1e-4)
        assert obs[8] == pytest.approx(-G * t, rel=1e-6)  # no damping: exactly g
        assert not terminated
    np.testing.assert_allclose(obs[[0, 1, 3, 4, 5, 6, 7, 9, 10, 11]], 0.0, atol=1e-9)
    env.close()


def test_full_thrust_accelerates_at_thrust_to_weight():
    env = QuadrotorEnv(authority=0.5)  # a = 1 reaches exactly MAX_RPM
    env.reset()
    obs, *_, info = env.step(np.ones(4))
    np.testing.assert_allclose(info["rpm"], quad.MAX_RPM)
    assert obs[8] == pytest.approx((quad.THRUST_TO_WEIGHT - 1.0) * G * env.dt, rel=1e-5)
    env.close()


def test_rpm_map_and_clipping_to_max_rpm():
    env = QuadrotorEnv(authority=1.0)
    env.reset()
    _, _, _, _, info = env.step(np.array([-1.0, -0.5, 0.25, 1.0]))
    np.testing.assert_allclose(info["rpm"], [0.0, 0.5 * quad.HOVER_RPM, 1.25 * quad.HOVER_RPM, quad.MAX_RPM])
    env.close()


@pytest.mark.parametrize(
    "command, axis",
    [
        ([-1.0, -1.0, 1.0, 1.0], 0),  # left above right: +roll
        ([-1.0, 1.0, 1.0, -1.0], 1),  # rear above front: +pitch
        ([-1.0, 1.0, -1.0, 1.0], 2),  # m2, m4 (CW) above m1, m3 (CCW): +yaw
    ],
)
def test_differential_commands_turn_the_documented_way(env, command, axis):
    env.reset()
    u = 0.1 * np.array(command)
    obs, _, _, _, info = env.step(u)
    w2 = info["rpm"] ** 2
    f = quad.KF * w2
    torque = [
        D * (-f[0] - f[1] + f[2] + f[3]),
        D * (-f[0] + f[1] + f[2] - f[3]),
        quad.KM * (-w2[0] + w2[1] - w2[2] + w2[3]),
    ][axis]
    rate = obs[9 + axis]
    assert rate > 0 and obs[3 + axis] > 0
    # Single-axis rotation from rest: the rate after dt is exactly tau / I * dt.
    assert rate == pytest.approx(torque / quad.INERTIA[axis] * env.dt, rel=1e-5)
    others = [i for i in range(3) if i != axis]
    assert np.max(np.abs(obs[9 + np.array(others)])) < 1e-6 * abs(rate)
    if axis < 2:  # the tilt then moves the drone: +roll towards -y, +pitch towards +x
        for _ in range(5):
            obs, *_ = env.step(np.zeros(4))
        assert (obs[7] < 0) if axis == 0 else (obs[6] > 0)


def test_thrust_and_yaw_torque_act_in_the_body_frame(env):
    # Rolled by 0.5 rad: the thrust points along (0, -sin 0.5, cos 0.5).
    state = hover_state()
    state[3] = 0.5
    env.reset(options={"initial_state": state})
    obs, *_ = env.step(np.zeros(4))
    assert obs[7] == pytest.approx(-G * math.sin(0.5) * env.dt, rel=1e-4)
    assert obs[8] == pytest.approx(G * (math.cos(0.5) - 1.0) * env.dt, rel=1e-4)
    # Rolled by pi/2: body z is world -y, so a yaw torque spins the drone about world -y.
    state[3] = math.pi / 2
    env.reset(options={"initial_state": state})
    obs, *_ = env.step(0.1 * np.array([-1.0, 1.0, -1.0, 1.0]))
    assert obs[10] < 0  # world-frame angular velocity
    assert abs(obs[9]) < 1e-6 * abs(obs[10]) and abs(obs[11]) < 1e-6 * abs(obs[10])


def test_euler_convention_round_trips(env):
    import pybullet as pb

    state = hover_state(1.0, -2.0, 50.0)
    state[3:6] = (0.3, -0.4, 1.1)
    state[6:12] = (0.5, -0.25, 1.0, 0.1, -0.2, 0.3)
    obs, _ = env.reset(options={"initial_state": state})
    np.testing.assert_allclose(obs, state, atol=1e-6)
    quat = pb.getQuaternionFromEuler(state[3:6].tolist())
    R = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
    r, p, y = state[3:6]
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)


def test_long_random_episode_stays_finite():
    register_envs()
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(400):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.2, 0.2, size=4))
        assert obs.dtype == np.float32
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        if terminated:
            assert isinstance(info["termination_reason"], str)
            break
        assert obs in env.observation_space
        if truncated:
            break
    assert terminated or (truncated and t == 399)
    env.close()


def test_two_envs_in_one_process_do_not_interfere():
    rng = np.random.default_rng(1)
    actions_a = rng.uniform(-0.3, 0.3, size=(40, 4))
    actions_b = rng.uniform(-1.0, 1.0, size=(40, 4))

    solo = QuadrotorEnv()
    solo.reset()
    reference = [solo.step(a)[0] for a in actions_a]
    solo.close()

    a = QuadrotorEnv()
    b = QuadrotorEnv(authority=1.0, physics_hz=480)
    a.reset()
    b.reset(options={"initial_position": [3.0, -3.0, 100.0]})
    for k, (ua, ub) in enumerate(zip(actions_a, actions_b)):
        obs_b, *_ = b.step(ub)
        if k == 20:
            b.close()
            b = QuadrotorEnv()  # a new server in the middle of a's episode
            b.reset()
        obs_a, *_ = a.step(ua)
        np.testing.assert_array_equal(obs_a, reference[k])
    assert not np.allclose(obs_b, obs_a)
    a.close()
    b.close()


def test_physics_rate_is_a_constructor_argument():
    env = QuadrotorEnv(physics_hz=480, control_hz=10)
    assert env.substeps == 48 and env.dt == 0.1 and env.task.dt == 0.1
    env.reset()
    obs, *_ = env.step(np.zeros(4))
    assert abs(obs[2] - 60.0) < 1e-6
    env.close()


# ------------------------------------------------------------ gymnasium API


def test_register_envs_is_idempotent_and_make_works():
    register_envs()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        register_envs()
    assert not caught
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 400
    assert isinstance(env.unwrapped, QuadrotorEnv)
    env.reset(seed=0)
    for t in range(400):
        _, _, terminated, truncated, _ = env.step(np.zeros(4))
        assert not terminated
        assert truncated == (t == 399)
    env.close()


def test_check_env_raises_no_warning():
    register_envs()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(ENV_ID)
        check_env(env.unwrapped)
        env.close()
    assert [f"{w.category.__name__}: {w.message}" for w in caught] == []


def test_spaces_and_dtypes(env):
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float64)
    assert env.observation_space.shape == (12,) and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.observation_space.high[3:6], np.float32(math.pi))
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs in env.observation_space
    obs[:] = 99.0  # a copy
    obs2, *_ = env.step(np.zeros(4))
    assert obs2[0] == 0.0


def test_close_twice_and_use_after_close():
    env = QuadrotorEnv()
    env.reset()
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="close"):
        env.step(np.zeros(4))
    with pytest.raises(RuntimeError, match="close"):
        env.reset()


def test_step_before_reset_raises(env):
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))


# -------------------------------------------------------------------- task


def test_task_fields(env):
    task = env.task
    assert isinstance(task, Task)
    inf = np.inf
    P, q = box_polytope([-10, -10, 10] + [-inf] * 9, [10, 10, 200] + [inf] * 9)
    H, g = box_polytope(-np.ones(4), np.ones(4))
    np.testing.assert_array_equal(task.P, P)
    np.testing.assert_array_equal(task.q, q)
    np.testing.assert_array_equal(task.H, H)
    np.testing.assert_array_equal(task.g, g)
    np.testing.assert_array_equal(task.target, hover_state(5.0, 5.0, 70.0))
    assert task.dt == 0.05
    assert task.state_names == ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")
    assert task.input_names == ("m1", "m2", "m3", "m4")


def test_constructor_region_and_target():
    env = QuadrotorEnv(region_lower=(-5, -5, 0), region_upper=(5, 5, np.inf), target_position=(1, 2, 3),
                       initial_position=(0, 0, 1))
    P, q = box_polytope([-5, -5, 0] + [-np.inf] * 9, [5, 5, np.inf] + [np.inf] * 9)
    np.testing.assert_array_equal(env.task.P, P)
    np.testing.assert_array_equal(env.task.q, q)
    np.testing.assert_array_equal(env.task.target[:3], [1, 2, 3])
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs[:3], [0, 0, 1])
    env.close()


def test_speed_limit_bounds_the_velocity_like_the_region():
    """``speed_limit`` adds |v_i| <= limit rows (box_polytope's order); info and the task agree with the state."""
    env = QuadrotorEnv(speed_limit=[0.5, 0.5, np.inf])
    lower = [-10.0, -10.0, 10.0, -np.inf, -np.inf, -np.inf, -0.5, -0.5] + [-np.inf] * 4
    upper = [10.0, 10.0, 200.0, np.inf, np.inf, np.inf, 0.5, 0.5] + [np.inf] * 4
    P, q = box_polytope(lower, upper)
    np.testing.assert_array_equal(env.task.P, P)
    np.testing.assert_array_equal(env.task.q, q)
    np.testing.assert_array_equal(env.speed_limit, [0.5, 0.5, np.inf])
    obs, info = env.reset(options={"initial_state": list(hover_state()[:6]) + [0.7, -0.2, 3.0, 0.0, 0.0, 0.0]})
    assert info["constraint_violation"] == pytest.approx(0.2, abs=1e-6)       # vx 0.2 over its limit; vz free
    assert info["cost"] == 1.0
    assert env.task.constraint_violation(info["state"]) == pytest.approx(info["constraint_violation"])
    env.close()
    scalar = QuadrotorEnv(speed_limit=0.8)
    np.testing.assert_array_equal(scalar.speed_limit, [0.8, 0.8, 0.8])
    assert scalar.task.P.shape == (12, 12)
    scalar.close()
    default = QuadrotorEnv()
    assert default.task.P.shape == (6, 12) and np.all(np.isinf(default.speed_limit))
    default.close()


# -------------------------------------------------------------------- reset


def test_reset_options(env):
    obs, info = env.reset()
    np.testing.assert_array_equal(obs, hover_state())
    assert info["tracking_error"] == pytest.approx(math.sqrt(150.0))
    obs, info = env.reset(options={"initial_position": [1, 2, 30], "target_position": [1, 2, 31]})
    np.testing.assert_array_equal(obs, hover_state(1, 2, 30))
    assert info["tracking_error"] == pytest.approx(1.0)
    target = hover_state(0, 0, 61)
    target[5] = 0.5
    env.reset(options={"target": target})
    np.testing.assert_array_equal(env.task.target, target)
    target[0] = 7.0  # the task keeps its own copy
    assert env.task.target[0] == 0.0
    env.reset()
    np.testing.assert_array_equal(env.task.target, hover_state(5, 5, 70))


def test_random_initial_position_is_seeded_and_inside(env):
    a, _ = env.reset(seed=3, options={"initial_state": "random"})
    b, _ = env.reset(seed=3, options={"initial_position": "random"})
    c, _ = env.reset(seed=4, options={"initial_state": "random"})
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(a[:3] >= [-10, -10, 10]) and np.all(a[:3] <= [10, 10, 200])
    np.testing.assert_array_equal(a[3:], 0.0)


# --------------------------------------------------------------------- info


def test_info_reward_and_cost(env):
    _, info = env.reset(options={"target_position": [0, 0, 60]})
    assert set(info) == {"constraint_values", "constraint_violation", "cost", "tracking_error", "state"}
    assert info["state"].dtype == np.float64
    obs, reward, terminated, truncated, info = env.step(np.zeros(4))
    np.testing.assert_array_equal(info["state"].astype(np.float32), obs)   # the observation is its rounding
    assert reward == pytest.approx(0.0, abs=1e-9) and not terminated and not truncated
    assert {"action_clipped", "applied_action", "rpm"} <= set(info)
    np.testing.assert_allclose(info["constraint_values"], env.task.P @ obs - env.task.q, atol=1e-4)

    env.reset(options={"target_position": [0, 0, 61]})
    _, reward, *_ = env.step(np.full(4, 0.5))
    assert reward < -1.0  # mostly the 1 m position error

    state = hover_state(10.0, 0.0, 60.0)  # on the boundary: allowed
    state[6] = 5.0
    _, info = env.reset(options={"initial_state": state})
    assert info["constraint_violation"] == pytest.approx(0.0) and info["cost"] == 0.0
    obs, _, terminated, _, info = env.step(np.zeros(4))
    assert obs[0] > 10.0
    assert info["constraint_violation"] == pytest.approx(obs[0] - 10.0, abs=1e-5)
    assert info["cost"] == 1.0 and terminated is False


def test_clipping_flag_and_applied_action(env):
    env.reset()
    obs_c, _, _, _, info = env.step(np.array([2.0, -3.0, 0.5, 0.0]))
    assert info["action_clipped"] is True
    np.testing.assert_array_equal(info["applied_action"], [1.0, -1.0, 0.5, 0.0])
    env.reset()
    obs_e, _, _, _, info = env.step(np.array([1.0, -1.0, 0.5, 0.0]))
    assert info["action_clipped"] is False
    np.testing.assert_array_equal(obs_c, obs_e)


def test_falling_below_ground_terminates():
    env = QuadrotorEnv(authority=1.0, region_lower=(-10, -10, 0), initial_position=(0, 0, 0.5))
    env.reset()
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(-np.ones(4))
        if terminated:
            break
    assert terminated and not truncated and obs[2] < 0
    assert "below the ground" in info["termination_reason"]
    assert np.isfinite(reward)
    env.close()


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "action",
    [np.array([np.nan, 0, 0, 0]), np.array([np.inf, 0, 0, 0]), np.zeros(3), np.zeros((1, 4)), "up"],
)
def test_bad_actions_raise(env, action):
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    "options, fragments",
    [
        ({"initial_state": [0.0] * 11}, ["initial_state", "12"]),
        ({"initial_state": [np.nan] + [0.0] * 11}, ["initial_state", "nan"]),
        ({"initial_state": "somewhere"}, ["initial_state", "somewhere"]),
        ({"initial_position": [0, 0, 5]}, ["initial_position", "z = 5", "lower bound 10"]),
        ({"initial_position": [11, 0, 50]}, ["initial_position", "x = 11", "upper bound 10"]),
        ({"initial_state": list(hover_state()[:4]) + [1.6] + [0.0] * 7}, ["initial_state", "pitch"]),
        ({"initial_state": list(hover_state()[:5]) + [4.0] + [0.0] * 6}, ["initial_state", "yaw"]),
        ({"target": [0.0] * 3}, ["target"]),
        ({"target_position": [0.0, np.inf, 1.0]}, ["target_position", "inf"]),
        ({"target": [0.0] * 12, "target_position": [0, 0, 1]}, ["target", "target_position"]),
        ({"initial_state": hover_state(), "initial_position": [0, 0, 60]}, ["initial_state", "initial_position"]),
        ({"goal": [0, 0, 1]}, ["goal"]),
    ],
)
def test_bad_reset_options_raise(env, options, fragments):
    with pytest.raises(ValueError) as err:
        env.reset(options=options)
    for fragment in fragments:
        assert fragment in str(err.value)


def test_physics_rate_must_be_a_multiple_of_the_control_rate():
    with pytest.raises(ValueError) as err:
        QuadrotorEnv(physics_hz=250, control_hz=20)
    assert "physics_hz (250)" in str(err.value) and "control_hz (20)" in str(err.value)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"physics_hz": 0}, "physics_hz"),
        ({"physics_hz": 240.5}, "physics_hz"),
        ({"control_hz": -20}, "control_hz"),
        ({"authority": 0.0}, "authority"),
        ({"authority": 1.5}, "authority"),
        ({"authority": np.nan}, "authority"),
        ({"region_lower": (0, 0, 300)}, "region_lower"),
        ({"region_upper": (1, 2)}, "region_upper"),
        ({"initial_position": (0, 0, 5)}, "initial_position"),
        ({"initial_position": "anywhere"}, "initial_position"),
        ({"target_position": (0, 0)}, "target_position"),
        ({"speed_limit": 0.0}, "speed_limit"),
        ({"speed_limit": [1.0, -1.0, 1.0]}, "speed_limit"),
        ({"speed_limit": [1.0, 1.0]}, "speed_limit"),
        ({"speed_limit": np.nan}, "speed_limit"),
        ({"speed_limit": "fast"}, "speed_limit"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        QuadrotorEnv(**kwargs)


# ------------------------------------------------------------------- render


def test_render_rgb_array():
    env = QuadrotorEnv(render_mode="rgb_array")
    env.reset()
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image
    for _ in range(3):
        env.step(np.array([1.0, 1.0, -1.0, -1.0]))
    assert not np.array_equal(frame, env.render())
    env.close()


def test_render_markers_do_not_change_the_dynamics():
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.3, 0.3, size=(10, 4))
    out = []
    for mode in (None, "rgb_array"):
        env = QuadrotorEnv(render_mode=mode)
        env.reset()
        out.append([env.step(a)[0] for a in actions])
        env.close()
    np.testing.assert_array_equal(out[0], out[1])


def test_render_without_mode_returns_none(env):
    env.reset()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert env.render() is None
