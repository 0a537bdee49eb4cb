"""The runner end to end: tables, schema, determinism, recorded failures, the CLI."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest
import yaml

from rkmpc_bench.cli import main
from rkmpc_bench.config import parse_experiment
from rkmpc_bench.metrics import TIMING_COLUMNS
from rkmpc_bench import run_experiment
from rkmpc_bench.runner import EPISODE_COLUMNS

STEP_COLUMNS = ["run_id", "env", "controller", "scenario", "seed", "t", "x_p", "y_p", "u",
                "violation", "wall_time_s", "solver_time_s", "status", "fallback"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from conftest import TINY
    out = tmp_path_factory.mktemp("tiny")
    return run_experiment(parse_experiment(TINY), output_dir=out, progress=False)


def test_tables_written_with_the_documented_schema(tiny_run):
    out = tiny_run.output_dir
    for name in ("steps.csv", "episodes.csv", "summary.csv", "plans.csv", "config.yaml", "versions.json", "task.json"):
        assert (out / name).exists(), name
    steps = pd.read_csv(out / "steps.csv")
    episodes = pd.read_csv(out / "episodes.csv")
    summary = pd.read_csv(out / "summary.csv")
    for col in STEP_COLUMNS:
        assert col in steps.columns, col
    assert list(episodes.columns[: len(EPISODE_COLUMNS)]) == list(EPISODE_COLUMNS)
    # both controllers x both cases x 2 seeds; 12 steps + the final state per episode
    assert len(episodes) == 8 and episodes["error"].isna().all()
    assert len(steps) == 8 * 13
    assert set(summary["controller"]) == {"nominal-kmpc", "rkmpc-paper"}
    assert set(summary["scenario"]) == {"case1", "case2"}
    assert (summary["runs"] == 2).all()
    # honest values: L_eps and terminal feasibility only for the robust controller
    rob = episodes[episodes["controller"] == "rkmpc-paper"]
    assert (rob["L_eps"] > 0).all() and (rob["terminal_feasible"] == False).all()  # noqa: E712
    assert episodes.loc[episodes["controller"] == "nominal-kmpc", "L_eps"].isna().all()
    assert (episodes["A_norm"] >= 1).all()
    # episode metrics agree with the step rows they came from
    for _, ep in episodes.iterrows():
        s = steps[steps["run_id"] == ep["run_id"]]
        closed = s[s["t"] > 0]
        assert ep["max_violation"] == pytest.approx(max(0.0, closed["violation"].max()))
        assert ep["violating_steps"] == int((closed["violation"] > 1e-6).sum())
        assert ep["final_error"] == pytest.approx(closed["tracking_error"].iloc[-1])
        acted = s[s["t"] < s["t"].max()]
        assert ep["wall_time_mean_s"] == pytest.approx(acted["wall_time_s"].mean())
        assert ep["fallback_steps"] == int(acted["fallback"].sum())
    # wall time is measured around act(), so it includes the solver time
    acted = steps.dropna(subset=["wall_time_s"])
    assert (acted["wall_time_s"] + 1e-6 >= acted["solver_time_s"]).all()
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["seeds"] == [0, 1] and cfg["controllers"][1]["defaults"]["horizon"] == 10


def test_same_config_same_tables(tiny_run, tmp_path):
    from conftest import TINY
    again = run_experiment(parse_experiment(TINY), output_dir=tmp_path, progress=False)
    for name in ("steps", "episodes", "summary", "plans"):
        a = getattr(tiny_run, name)
        b = getattr(again, name)
        drop = [c for c in a.columns if c in TIMING_COLUMNS]
        pd.testing.assert_frame_equal(a.drop(columns=drop), b.drop(columns=drop))


def test_exception_in_an_episode_is_recorded(tiny_config, tmp_path, monkeypatch):
    tiny_config["controller_defaults"] = {"Q": [1.0, 1.0], "R": 0.01}   # the user controller takes no MPC settings
    mod = tmp_path / "user_ctrl.py"
    mod.write_text(textwrap.dedent('''
        import numpy as np
        from rkmpc_bench import Controller, StepStats

        class Boom(Controller):
            """Acts twice, then raises."""
            def fit(self, dataset):
                return self
            def reset(self, obs, task):
                self.k = 0
            def act(self, obs):
                self.k += 1
                if self.k > 2:
                    raise RuntimeError("boom at step 3")
                self.last_stats = StepStats()
                return np.zeros(1)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    tiny_config["controllers"] = [{"name": "user_ctrl:Boom"}, {"name": "zero"}]
    tiny_config["seeds"] = [0]
    res = run_experiment(parse_experiment(tiny_config), output_dir=tmp_path / "out", progress=False)
    ep = res.episodes.set_index("controller")
    assert "boom at step 3" in ep.loc["user_ctrl:Boom"].iloc[0]["error"]
    assert ep.loc["zero"].isna()["error"].all() or (ep.loc["zero"]["error"] == "").all()
    assert res.summary.set_index("controller").loc["user_ctrl:Boom", "failed_runs"].max() == 1
    # the steps before the failure are kept
    boom_steps = res.steps[res.steps["controller"] == "user_ctrl:Boom"]
    assert len(boom_steps) == 2 * 2  # two scenarios x two recorded steps


def test_cli_end_to_end(tiny_config, tmp_path, capsys):
    tiny_config["seeds"] = [0]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config))
    out = tmp_path / "res"
    assert main(["run", str(cfg), "--output", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "rkmpc-paper" in printed and "nominal-kmpc" in printed and str(out) in printed
    assert (out / "summary.csv").exists()
    # a bad config: clear message, exit code 2, nothing written
    tiny_config["controllers"][0]["params"] = {"horizon": "ten"}
    cfg.write_text(yaml.safe_dump(tiny_config))
    assert main(["run", str(cfg), "--output", str(tmp_path / "bad"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "horizon" in err and "ten" in err
    assert not (tmp_path / "bad").exists()


def test_console_script_lists_everything():
    res = subprocess.run([sys.executable, "-m", "rkmpc_bench.cli", "list"], capture_output=True, text=True, check=True)
    for needle in ("rkmpc_bench/Duffing-v0", "nominal-kmpc", "rkmpc-paper", "duffing_paper"):
        assert needle in res.stdout


def test_atomic_writes_leave_no_partial_file(tmp_path, monkeypatch):
    from rkmpc_bench import io

    target = tmp_path / "t.csv"
    io.write_csv_atomic(pd.DataFrame({"a": [1]}), target)

    class Boom(Exception):
        pass

    def broken_fsync(fd):
        raise Boom()

    monkeypatch.setattr(io.os, "fsync", broken_fsync)
    with pytest.raises(Boom):
        io.write_csv_atomic(pd.DataFrame({"a": [2, 3]}), target)
    assert pd.read_csv(target)["a"].tolist() == [1]  # the old table is intact
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]  # and no temp file is left


def test_a_results_folders_config_runs_again(tiny_run, tmp_path):
    """``config.yaml`` of a results folder (the resolved config, with its ``run`` record and each controller's
    ``defaults``) is a config: running it gives the same tables."""
    from rkmpc_bench import load_config

    exp = load_config(tiny_run.output_dir / "config.yaml")
    assert [c.defaults for c in exp.controllers] == [c.defaults for c in parse_experiment(
        __import__("conftest").TINY).controllers]
    again = run_experiment(exp, output_dir=tmp_path / "again", progress=False)
    for name in ("steps", "episodes", "summary", "plans"):
        a, b = getattr(tiny_run, name), getattr(again, name)
        drop = [c for c in a.columns if c in TIMING_COLUMNS]
        pd.testing.assert_frame_equal(a.drop(columns=drop), b.drop(columns=drop))
    raw = yaml.safe_load((tiny_run.output_dir / "config.yaml").read_text())
    raw["controllers"][0]["defaults"] = {"horizn": 3}
    with pytest.raises(ValueError, match="no controller uses the default 'horizn'"):
        from rkmpc_bench.config import validate_experiment
        validate_experiment(parse_experiment(raw))
    raw["controllers"][0]["defaults"], raw["run"] = [1], None
    with pytest.raises(ValueError, match=r"controllers\[0\].defaults: expected a mapping"):
        parse_experiment(raw)
    raw["controllers"][0]["defaults"], raw["run"] = {}, "yes"
    with pytest.raises(ValueError, match="run: expected the mapping"):
        parse_experiment(raw)


def test_every_committed_run_folders_config_reads():
    """The resolved config of every committed run folder reads back as a config (sweep folders record a grid)."""
    from pathlib import Path

    from rkmpc_bench import load_config

    root = Path(__file__).resolve().parents[1] / "results"
    read = 0
    for path in sorted(root.rglob("config.yaml")):
        raw = yaml.safe_load(path.read_text())
        if (raw.get("run") or {}).get("kind") == "run":
            exp = load_config(path)
            assert exp.name == raw["name"] and len(exp.controllers) == len(raw["controllers"]), path
            read += 1
    assert read >= 5
