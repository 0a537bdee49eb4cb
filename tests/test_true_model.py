"""The envs' true discrete-time models reproduce ``env.step`` (numpy to round-off, CasADi to 1e-12)."""
import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import rkmpc_bench  # noqa: F401
from rkmpc_bench.true_model import true_model_of

CASES = [
    ("rkmpc_bench/Duffing-v0", {}),
    ("rkmpc_bench/Duffing-v0", {"max_force": 2.0, "substeps": 3}),
    ("rkmpc_bench/Duffing-v0", {"input_disturbance": {"value": [0.3], "start": 0.5, "end": 2.0},
                                "parameter_drift": {"param": "a", "value": 0.5, "start": 1.0, "duration": 2.0}}),
    ("rkmpc_bench/VanDerPol-v0", {}),
    ("rkmpc_bench/VanDerPol-v0", {"dt": 0.05, "substeps": 5, "parameter_drift": {"param": "mu", "value": 1.0}}),
]


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_numpy_and_casadi_models_reproduce_step(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(7)
    for episode in range(3):
        start = {"initial_state": [rng.uniform(-1, 1), rng.uniform(-0.3, 0.3)]} if episode else None
        obs, _ = env.reset(seed=episode, options=start)
        model = true_model_of(env)
        assert model is not None and model.exact and model.unmodelled == ()
        x = np.asarray(obs, dtype=float)
        xs, us = [x], []
        for k in range(40):
            u = rng.uniform(-1.3, 1.3, size=1)  # beyond the box too: the model clips as the env does
            x_model = model.step(x, u, k)
            p = model.stage_parameters(k)
            x_sym = np.array(ca.DM(model.step_casadi(ca.DM(x), ca.DM(model.clip(u)), p))).ravel()
            obs, *_ = env.step(u)
            assert np.array_equal(x_model, obs), (k, x_model, obs)  # same operations: bit for bit
            np.testing.assert_allclose(x_sym, obs, rtol=0, atol=1e-12)
            x = np.asarray(obs, dtype=float)
            xs.append(x)
            us.append(model.clip(u))
        np.testing.assert_array_equal(model.rollout(xs[0], np.array(us)), np.array(xs))
    env.close()


def test_model_names_the_random_uncertainty_it_does_not_model():
    env = gym.make("rkmpc_bench/Duffing-v0", process_noise=[0.01, 0.01], measurement_noise=[0.0, 0.02])
    env.reset(seed=0)
    assert set(true_model_of(env).unmodelled) == {"process_noise", "measurement_noise"}
    env.close()


def test_symbolic_model_is_differentiable():
    env = gym.make("rkmpc_bench/Duffing-v0")
    env.reset(seed=0)
    model = true_model_of(env)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [model.step_casadi(x, u, model.stage_parameters(0))])
    J = ca.Function("J", [x, u], [ca.jacobian(f(x, u), ca.vertcat(x, u))])
    x0, u0 = np.array([0.3, -0.2]), np.array([0.4])
    num = np.zeros((2, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        z = np.concatenate([x0, u0])
        hi = model.step((z + e)[:2], (z + e)[2:], 0)
        lo = model.step((z - e)[:2], (z - e)[2:], 0)
        num[:, j] = (hi - lo) / 2e-6
    np.testing.assert_allclose(np.array(J(x0, u0)), num, atol=1e-6)
    env.close()
