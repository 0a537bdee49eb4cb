"""The two shipped quadrotor configs: they parse, validate, say what they claim, and run.

The short runs shrink everything (1 seed, a few closed-loop steps, a small
dataset) so that the whole module stays well under a minute; they check the
plumbing (data policy, lifting, every controller, the standard tables), not
the results.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pybullet")

from rkmpc_bench import load_config  # noqa: E402
from rkmpc_bench.config import shipped_configs, validate_experiment  # noqa: E402
from rkmpc_bench import run_experiment  # noqa: E402
from rkmpc_bench.runner import EPISODE_COLUMNS  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PAPER = CONFIGS / "quadrotor_waypoint.yaml"
MORE = CONFIGS / "quadrotor_waypoint_more_data.yaml"
HOVER_START = [0.0, 0.0, 60.0] + [0.0] * 9
HOVER_TARGET = [5.0, 5.0, 70.0] + [0.0] * 9
TABLES = ("steps.csv", "episodes.csv", "summary.csv", "plans.csv", "config.yaml", "versions.json", "task.json")


@pytest.fixture(scope="module")
def paper():
    return load_config(PAPER)


@pytest.fixture(scope="module")
def more():
    return load_config(MORE)


def _by_name(exp):
    return {c.name: c for c in exp.controllers}


def test_both_configs_are_shipped_under_their_names():
    shipped = shipped_configs()
    assert "quadrotor_waypoint" in shipped and "quadrotor_waypoint_more_data" in shipped


@pytest.mark.parametrize("path", [PAPER, MORE], ids=["paper", "more_data"])
def test_config_validates(path):
    exp = load_config(path)
    validate_experiment(exp)  # builds the env, resets it at every scenario, builds every controller
    assert exp.env.id == "rkmpc_bench/Quadrotor-v0"
    assert len(exp.seeds) >= 3
    assert exp.episode_steps == 200  # 10 s at t_s = 0.05 s
    assert [s.name for s in exp.scenarios] == ["waypoint"]
    assert exp.scenarios[0].initial_state == HOVER_START
    assert exp.scenarios[0].target == HOVER_TARGET
    names = [c.name for c in exp.controllers]
    assert "nominal-kmpc" in names and "pid-hover" in names
    # one cost for every MPC, from controller_defaults only (no controller overrides it)
    for c in exp.controllers:
        assert "Q" not in c.params and "R" not in c.params
        assert c.defaults["d_x"] == 2 and c.defaults["d_u"] == 2 and c.defaults["horizon"] == 15


def test_paper_config_is_the_printed_setting(paper):
    assert paper.data.trajectories * paper.data.steps == 50  # N_D = 50
    assert (paper.data.trajectories, paper.data.steps) == (5, 10)
    assert paper.data.policy == "random" and paper.data.action_scale == 1.0
    ctrl = _by_name(paper)
    assert set(ctrl) == {"nominal-kmpc", "rkmpc-paper", "rkmpc", "pid-hover", "oracle-nmpc"}
    for name in ("nominal-kmpc", "rkmpc-paper"):
        p = ctrl[name].params
        assert p["ridge"] == 0.0 and p["history"] == "zeros" and p["solver"]["name"] == "ECOS"
    # rkmpc keeps its own defaults (ridge auto, history repeat, CLARABEL) and only adds the lifting and the
    # iteration cap every controller of this config has
    rk = ctrl["rkmpc"].params
    assert "ridge" not in rk and "history" not in rk and "name" not in rk["solver"]
    assert ctrl["rkmpc"].make().solver.name == "CLARABEL"
    assert list(rk.get("relative", ctrl["rkmpc"].defaults.get("relative", []))) == ["x", "y", "z"]


def test_more_data_config_explores_around_the_pid(more, paper):
    pol = more.data.policy
    assert isinstance(pol, dict) and pol["controller"] == "pid-hover" and pol["noise"] > 0
    assert more.data.trajectories * more.data.steps >= 200  # a whole flight and some hover at the target
    assert more.data.trajectories * more.data.steps > paper.data.trajectories * paper.data.steps
    for c in more.controllers:
        if c.name not in ("pid-hover", "oracle-nmpc"):   # the Koopman MPCs (the oracle has the true model)
            assert list(c.params.get("relative", c.defaults.get("relative", []))) == ["x", "y", "z"]
    # both configs use the same cost and the same reach criterion
    assert paper.controllers[0].defaults["Q"] == more.controllers[0].defaults["Q"]
    assert paper.controllers[0].defaults["R"] == more.controllers[0].defaults["R"]
    assert paper.reach_tol == more.reach_tol


def _short(exp, steps, data=None):
    exp = replace(exp, seeds=(exp.seeds[0],), episode_steps=steps, plan_steps=(0,))
    if data is not None:
        exp = replace(exp, data=replace(exp.data, **data))
    return exp


@pytest.mark.parametrize("which", ["paper", "more_data"])
def test_a_very_short_run_writes_the_standard_tables(which, tmp_path):
    if which == "paper":
        exp = _short(load_config(PAPER), steps=2)
    else:
        exp = _short(load_config(MORE), steps=3, data={"trajectories": 2, "steps": 40})
    res = run_experiment(exp, output_dir=tmp_path, progress=False, certify=False)  # the certificate (60 s for the quadrotor) has its own tests
    for name in TABLES:
        assert (tmp_path / name).exists(), name
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    summary = pd.read_csv(tmp_path / "summary.csv")
    steps = pd.read_csv(tmp_path / "steps.csv")
    labels = [c.label for c in exp.controllers]
    assert list(episodes.columns[: len(EPISODE_COLUMNS)]) == list(EPISODE_COLUMNS)
    assert list(episodes["controller"]) == labels
    assert episodes["error"].isna().all(), episodes["error"].tolist()
    assert (episodes["n_train"] == exp.data.trajectories * exp.data.steps).all()
    assert set(summary["controller"]) == set(labels) and (summary["runs"] == 1).all()
    # every episode: states t = 0..T with the quadrotor's named columns, one action per step
    for col in ("x", "y", "z", "roll", "pitch", "yaw", "m1", "m4", "violation", "wall_time_s"):
        assert col in steps.columns, col
    assert (steps.groupby("controller").size() == exp.episode_steps + 1).all()
    assert np.allclose(steps.loc[steps["t"] == 0, ["x", "y", "z"]].to_numpy(), [0.0, 0.0, 60.0])
    assert res.summary is not None and len(res.summary) == len(labels)



SPEED = CONFIGS / "quadrotor_speed_limit.yaml"


def test_speed_limit_config_is_the_more_data_task_under_a_speed_limit(more, tmp_path):
    """``quadrotor_speed_limit``: the more-data task and cost with the env's speed limit, which the task declares
    (12 rows) and the runner scores; a very short run writes the standard tables."""
    from rkmpc_bench import make_env

    exp = load_config(SPEED)
    assert exp.env.kwargs["speed_limit"] == [0.5, 0.5, 1.0]
    assert exp.scenarios[0].initial_state == more.scenarios[0].initial_state
    assert exp.scenarios[0].target == more.scenarios[0].target
    assert exp.controllers[0].defaults["Q"] == more.controllers[0].defaults["Q"]
    assert {c.name for c in exp.controllers} == {"nominal-kmpc", "rkmpc", "pid-hover", "oracle-nmpc"}
    exp = _short(exp, steps=3, data={"trajectories": 1, "steps": 40})
    run_experiment(exp, output_dir=tmp_path, progress=False, certify=False)
    for name in TABLES:
        assert (tmp_path / name).exists(), name
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert episodes["error"].isna().all(), episodes["error"].tolist()
    env = make_env(exp, exp.scenarios[0])
    task = env.get_wrapper_attr("task")
    env.close()
    assert task.P.shape == (12, 12)
    steps = pd.read_csv(tmp_path / "steps.csv")
    x = steps[["x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz"]].to_numpy()
    np.testing.assert_allclose(steps["violation"], (x @ task.P.T - task.q).max(axis=1), atol=1e-5)
