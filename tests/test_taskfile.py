"""task.json: written by runs and sweeps, read by the report without the env, added to old folders."""
from __future__ import annotations

import copy
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

import rkmpc_bench  # noqa: F401  (registers the envs)
from rkmpc_bench import figures, report, report_data
from rkmpc_bench.cli import main
from rkmpc_bench import load_config
from rkmpc_bench import run_experiment
from rkmpc_bench.sweep import run_sweep
from rkmpc_bench import Task, box_polytope
from rkmpc_bench.taskfile import (TASK_FILE, experiment_record, read_task_file, task_entry, tasks_by_scenario,
                                  write_task_file)

TIGHT = {"state_lower": [-3.0, -0.4], "state_upper": [0.75, 0.4]}
CONFIG = {
    "name": "task_json",
    "env": {"id": "rkmpc_bench/Duffing-v0"},
    "episode_steps": 6,
    "seeds": [0, 1],
    "plan_steps": [],
    "data": {"trajectories": 2, "steps": 4},
    "scenarios": [
        {"name": "case1", "initial_state": [0.5, 0.0], "target": [-1.25, 0.0]},
        {"name": "tight_noisy", "initial_state": [0.5, 0.0], "target": [0.0, 0.0],
         "env_kwargs": {**TIGHT, "process_noise": 0.002}},
    ],
    "controllers": [{"name": "zero"}],
}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    run_experiment(load_config(copy.deepcopy(CONFIG)), output_dir=out, progress=False, certify=False, report=True)
    return out


@pytest.fixture()
def run_copy(run_dir, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(run_dir, dst)
    return dst


def _declared(env_kwargs, options):
    env = gym.make("rkmpc_bench/Duffing-v0", disable_env_checker=True, **env_kwargs)
    env.reset(seed=0, options=options)
    task = env.get_wrapper_attr("task")
    env.close()
    return task


@pytest.fixture()
def no_env(monkeypatch):
    """Every way of making an env raises, as when the env's package is not installed."""
    def unavailable(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'the_env_package'")

    monkeypatch.setattr(gym, "make", unavailable)
    monkeypatch.setattr(gym.envs.registration, "make", unavailable)


# ------------------------------------------------------------------ the run writes it
def test_run_writes_every_scenarios_declared_task(run_dir):
    record = read_task_file(run_dir)
    assert record["format"] == 1 and record["written_by"] == "run"
    assert record["env"] == "rkmpc_bench/Duffing-v0" and list(record["scenarios"]) == ["case1", "tight_noisy"]
    for sc in CONFIG["scenarios"]:
        entry = record["scenarios"][sc["name"]]
        task = _declared(sc.get("env_kwargs", {}), {"initial_state": sc["initial_state"], "target": sc["target"]})
        for key in ("P", "q", "H", "g", "target"):
            np.testing.assert_array_equal(np.asarray(entry[key], float), getattr(task, key), err_msg=key)
        assert entry["dt"] == task.dt == pytest.approx(0.1)
        assert entry["state_names"] == ["x_p", "y_p"] and entry["input_names"] == ["u"]
        assert entry["state_units"] == ["-", "1/s"] and entry["input_units"] == ["-"]   # as the Duffing env declares
        assert entry["uncertainty"] == task.uncertainty
        assert entry["env_kwargs"] == sc.get("env_kwargs", {})
    assert record["scenarios"]["tight_noisy"]["q"] == [0.75, 0.4, 3.0, 0.4]     # the scenario's own box
    assert record["scenarios"]["tight_noisy"]["uncertainty"] == {"process_noise": [0.002, 0.002]}
    assert record["scenarios"]["case1"]["uncertainty"] == {}


def test_task_json_is_deterministic(run_dir, tmp_path):
    again = tmp_path / "again"
    run_experiment(load_config(copy.deepcopy(CONFIG)), output_dir=again, progress=False, certify=False)
    assert (again / TASK_FILE).read_bytes() == (run_dir / TASK_FILE).read_bytes()


# ------------------------------------------------------------------ the report reads it
def test_report_from_task_json_with_the_env_unimportable(run_copy, no_env):
    with pytest.raises(ModuleNotFoundError):
        gym.make("rkmpc_bench/Duffing-v0")
    text = report.write_report(run_copy).read_text()
    assert "task (bounds, targets, dt, names, units): `task.json` in this folder" in text
    assert "state constraints of scenario `case1` (box rows): -3 <= x_p <= 0.75, -3 <= y_p <= 0.75" in text
    assert "state constraints of scenario `tight_noisy` (box rows): -3 <= x_p <= 0.75, -0.4 <= y_p <= 0.4" in text
    assert 'declared uncertainty of scenario `tight_noisy`: {"process_noise": [0.002, 0.002]}' in text
    assert "dt = 0.1 s" in text
    assert "could not be instantiated" not in text and "rebuilt" not in text
    for sc in ("case1", "tight_noisy"):
        assert (run_copy / "figures" / f"{sc}_states.png").is_file()
    info = report.task_info(report.load_results(run_copy))
    assert info.source == "task.json"
    np.testing.assert_array_equal(info.targets["tight_noisy"], [0.0, 0.0])
    assert info.for_scenario("tight_noisy").upper == {"x_p": 0.75, "y_p": 0.4}
    assert info.for_scenario("case1").upper == {"x_p": 0.75, "y_p": 0.75}


def test_report_without_task_json_and_env_says_what_it_lacks(run_copy, no_env):
    (run_copy / TASK_FILE).unlink()
    text = report.write_report(run_copy).read_text()
    assert "has no `task.json`" in text and "could not be instantiated" in text
    assert "ModuleNotFoundError: No module named 'the_env_package'" in text
    for lack in ("lacks the constraint bounds", "the sampling time (time axes in steps)", "the declared uncertainty"):
        assert lack in text, lack
    assert "state constraints" not in text
    assert (run_copy / "figures" / "case1_states.png").is_file()            # the report is still written
    info = report.task_info(report.load_results(run_copy))
    assert info.source == "tables" and info.state_names == ["x_p", "y_p"] and info.dt is None


def test_report_without_task_json_rebuilds_it_from_the_config_and_says_so(run_copy):
    (run_copy / TASK_FILE).unlink()
    text = report.write_report(run_copy).read_text()
    assert "rebuilt from config.yaml (no usable task.json)" in text
    assert "units are guessed from the env id" not in text               # the rebuilt task declares its units
    assert "-0.4 <= y_p <= 0.4" in text                                  # per-scenario boxes, as the run had them
    assert not (run_copy / TASK_FILE).exists()                            # the report writes no task.json


def test_unreadable_task_json_is_said_and_not_trusted(run_copy):
    (run_copy / TASK_FILE).write_text('{"format": 1, "env": "x", "scenarios": {"a": {"P": [[1, 0]]}}}\n')
    text = report.write_report(run_copy).read_text()
    assert "`task.json` is unreadable (task.json.scenarios.a: lacks q, H, g, target, dt" in text
    assert "rebuilt from config.yaml (no usable task.json)" in text
    assert str(run_copy) not in text                                       # no absolute path


def test_declared_units_label_the_axes():
    P, q = box_polytope([-1.0, -2.0], [1.0, 2.0])
    H, g = box_polytope([-1.0], [1.0])
    task = Task(P, q, H, g, target=[0.0, 0.0], dt=0.05, state_names=("theta", "omega"), input_names=("tau",),
                state_units=("rad", "rad/s"), input_units=("N m",))
    entry = task_entry(task)
    assert entry["state_units"] == ["rad", "rad/s"] and entry["input_units"] == ["N m"]
    record = {"format": 1, "written_by": "run", "env": "my:Pendulum-v0", "env_kwargs": {}, "scenarios": {"s": entry}}
    res = report.Results(path=None, config={}, steps=None, episodes=None, summary=None, plans=None, versions=None)
    info = report_data._info_from_record(res, record)
    assert figures._unit(info, "theta") == "theta [rad]" and figures._unit(info, "omega") == "omega [rad/s]"
    with pytest.raises(ValueError, match="state_units"):
        Task(P, q, H, g, target=[0.0, 0.0], dt=0.05, state_names=("theta", "omega"), input_names=("tau",),
             state_units=("rad",))


def test_task_wrapper_passes_units_on():
    from rkmpc_bench import TaskWrapper
    from rkmpc_bench.wrappers import pendulum_obs_to_state, pendulum_set_state

    env = TaskWrapper(gym.make("Pendulum-v1"), target=[0.0, 0.0], state_lower=[-np.inf, -1.5],
                      state_upper=[np.inf, 1.5], state_names=("theta", "theta_dot"), state_units=("rad", "rad/s"),
                      input_units=("N m",), obs_to_state=pendulum_obs_to_state, set_state=pendulum_set_state)
    env.reset(seed=0, options={"target": [0.1, 0.0]})
    entry = task_entry(env.get_wrapper_attr("task"))
    assert entry["state_units"] == ["rad", "rad/s"] and entry["input_units"] == ["N m"]
    assert entry["target"] == [0.1, 0.0]
    with pytest.raises(ValueError, match="state_units"):
        TaskWrapper(gym.make("Pendulum-v1"), target=[0.0, 0.0], state_units="rad",
                    obs_to_state=pendulum_obs_to_state)


# ------------------------------------------------------------------ rkmpc-bench task
def test_task_command_adds_task_json_to_an_old_folder(run_copy, capsys):
    original = read_task_file(run_copy)
    (run_copy / TASK_FILE).unlink()
    assert main(["task", str(run_copy)]) == 0
    rebuilt = read_task_file(run_copy)
    assert rebuilt["written_by"] == "rkmpc-bench task"
    assert rebuilt["scenarios"] == original["scenarios"]
    assert main(["task", str(run_copy)]) == 2                              # not silently replaced
    assert "exists already (--overwrite rebuilds it)" in capsys.readouterr().err
    assert main(["task", str(run_copy), "--overwrite"]) == 0
    text = report.write_report(run_copy).read_text()
    assert "was added after the run (`rkmpc-bench task`)" in text


def test_task_command_on_a_folder_without_config(tmp_path, capsys):
    assert main(["task", str(tmp_path)]) == 2
    assert "has no config.yaml" in capsys.readouterr().err
    assert not (tmp_path / TASK_FILE).exists()


def test_task_command_names_the_env_it_cannot_make(run_copy, no_env, capsys):
    (run_copy / TASK_FILE).unlink()
    assert main(["task", str(run_copy)]) == 2
    err = capsys.readouterr().err
    assert "cannot rebuild the task" in err and "the_env_package" in err
    assert not (run_copy / TASK_FILE).exists()


# ------------------------------------------------------------------ sweeps
def test_sweep_writes_one_task_per_point_and_scenario(tmp_path):
    raw = {**copy.deepcopy(CONFIG), "name": "task_sweep", "seeds": [0],
           "sweep": {"grid": {"env.kwargs.state_upper": [[0.75, 0.75], [0.7, 0.75]]}}}
    raw["scenarios"] = raw["scenarios"][:1]
    out = tmp_path / "sweep"
    run_sweep(raw, output_dir=out, workers=1, progress=False, certify=False)
    record = read_task_file(out)
    assert record["written_by"] == "sweep" and list(record["points"]) == ["p000", "p001"]
    assert [record["points"][p]["scenarios"]["case1"]["q"][0] for p in ("p000", "p001")] == [0.75, 0.7]
    env_id, entries, notes = tasks_by_scenario(record)
    assert env_id == "rkmpc_bench/Duffing-v0" and entries["case1"]["q"][0] == 0.75
    assert len(notes) == 1 and "`p000` and `p001`" in notes[0]
    # added again from the sweep's config.yaml, point by point
    (out / TASK_FILE).unlink()
    assert main(["task", str(out)]) == 0
    assert read_task_file(out)["points"] == record["points"]


def test_read_task_file_refuses_what_does_not_follow_the_schema(tmp_path):
    assert read_task_file(tmp_path) is None
    (tmp_path / TASK_FILE).write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_task_file(tmp_path)
    record = experiment_record(load_config(copy.deepcopy(CONFIG)).to_dict())
    write_task_file(tmp_path, {**record, "format": 2})
    with pytest.raises(ValueError, match="format 1"):
        read_task_file(tmp_path)
    bad = json.loads(json.dumps(record))
    bad["scenarios"]["case1"]["P"] = [[1.0, 0.0, 0.0]]
    write_task_file(tmp_path, bad)
    with pytest.raises(ValueError, match=r"scenarios\.case1: P has shape"):
        read_task_file(tmp_path)
