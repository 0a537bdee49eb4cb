"""Tests of the reporting module (rkmpc_bench.report): report.md, figures, compare, CLI."""
from __future__ import annotations

import argparse
import math
import re
import shutil

import gymnasium as gym
import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
import yaml
from gymnasium import spaces

import rkmpc_bench  # noqa: F401  (registers the envs)
from rkmpc_bench import figures, report, report_tables
from rkmpc_bench import load_config
from rkmpc_bench.config import parse_experiment
from rkmpc_bench.io import write_csv_atomic, write_metadata
from rkmpc_bench.metrics import episode_metrics, summarize
from rkmpc_bench import run_experiment
from rkmpc_bench import Task, box_polytope

TINY = {
    "name": "tiny_duffing",
    "env": {"id": "rkmpc_bench/Duffing-v0"},
    "episode_steps": 15,
    "seeds": [0, 1],
    "plan_steps": [0, 5],
    "data": {"trajectories": 5, "steps": 6},
    "controller_defaults": {"d_x": 3, "d_u": 3, "horizon": 10, "Q": [1.0, 1.0], "R": 0.01, "ridge": 0.0,
                            "history": "zeros", "solver": "ECOS"},
    "scenarios": [
        {"name": "case1", "initial_state": [0.5, 0.0], "target": [-1.25, 0.0]},
        {"name": "case2", "initial_state": [-0.5, -2.0], "target": [0.0, 0.0]},
    ],
    "controllers": [{"name": "nominal-kmpc"}, {"name": "rkmpc-paper"}],
}
KINDS = ("states", "phase", "violation")
REL = 10 ** (1 - report.SIG_DIGITS) / 2 * 1.02   # half a unit in the last printed digit, relative


# ----------------------------------------------------------------------------
# fixtures
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def duffing_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("duffing")
    run_experiment(load_config(TINY), output_dir=out, progress=False)
    return out


@pytest.fixture(scope="module")
def duffing_report(duffing_dir):
    return report.write_report(duffing_dir)


@pytest.fixture()
def duffing_copy(duffing_dir, duffing_report, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(duffing_dir, dst)
    shutil.rmtree(dst / "figures")
    (dst / "report.md").unlink()
    return dst


QUAD_STATES = ("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")
QUAD_ID = "rkmpc_test/Quadrotor-v0"


class FakeQuadrotor(gym.Env):
    """Declares a quadrotor-like task (12 states, operating-region box on x, y, z); no dynamics."""

    def __init__(self, half_width: float = 10.0):
        inf = np.inf
        P, q = box_polytope([-half_width, -half_width, 10.0] + [-inf] * 9, [half_width, half_width, 200.0] + [inf] * 9)
        H, g = box_polytope([-1.0] * 4, [1.0] * 4)
        self._task = Task(P=P, q=q, H=H, g=g, target=[5.0, 5.0, 70.0] + [0.0] * 9, dt=0.05,
                          state_names=QUAD_STATES, input_names=("u0", "u1", "u2", "u3"))
        self.observation_space = spaces.Box(-np.inf, np.inf, (12,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float64)

    @property
    def task(self):
        return self._task

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and options.get("target") is not None:
            self._task = self._task.with_target(options["target"])
        return np.zeros(12), {}

    def step(self, action):
        return np.zeros(12), 0.0, False, False, {}


def _synthetic_quadrotor(out, env_id=QUAD_ID, seeds=(0, 1, 2, 3), n_steps=40):
    """A results folder as the runner would write it, for a quadrotor env, from made-up trajectories."""
    if QUAD_ID not in gym.registry:
        gym.register(id=QUAD_ID, entry_point=FakeQuadrotor)
    task = FakeQuadrotor().task
    start = np.array([0.0, 0.0, 60.0] + [0.0] * 9)
    target = np.array([5.0, 5.0, 70.0] + [0.0] * 9)
    cfg = parse_experiment({
        "name": "quad_synthetic", "env": {"id": env_id}, "episode_steps": n_steps, "seeds": list(seeds),
        "plan_steps": [0, 10],
        "scenarios": [{"name": "hover", "initial_state": start.tolist(), "target": target.tolist()}],
        "controllers": [{"name": "nominal-kmpc"}, {"name": "rkmpc-paper"}],
    })
    write_metadata(out, cfg.to_dict())
    rng = np.random.default_rng(0)
    steps, episodes, plans = [], [], []
    for seed in seeds:
        for ctrl, overshoot in (("nominal-kmpc", 9.0), ("rkmpc-paper", 0.5)):
            run_id = f"hover/{ctrl}/seed{seed}"
            base = {"run_id": run_id, "env": env_id, "controller": ctrl, "scenario": "hover", "seed": seed}
            tt = np.arange(n_steps + 1)
            s = 1 - np.exp(-tt / 8.0)
            xs = start + np.outer(s, target - start)
            xs[:, 0] += overshoot * np.sin(np.pi * tt / n_steps) * (1 + 0.1 * seed)   # nominal leaves x <= 10
            xs[:, 3:6] = 0.05 * np.sin(tt / 5.0 + seed)[:, None]
            rows = []
            for t, x in zip(tt, xs):
                last = t == n_steps
                row = {"t": int(t), **dict(zip(QUAD_STATES, x))}
                row.update({f"u{i}": np.nan if last else 0.1 for i in range(4)})
                row.update(violation=task.constraint_violation(x), tracking_error=float(np.linalg.norm(x - target)),
                           action_clipped=False,
                           wall_time_s=np.nan if last else float(rng.uniform(0.02, 0.08)),
                           solver_time_s=np.nan if last else float(rng.uniform(0.01, 0.05)),
                           status="" if last else "optimal", objective=np.nan, fallback=False, fallback_kind="")
                rows.append(row)
            df = pd.DataFrame(rows)
            ep = {**base, **episode_metrics(df, 1e-6, 0.05), "error": ""}
            episodes.append(ep)
            for k, v in reversed(base.items()):
                df.insert(0, k, v)
            steps.append(df)
            if seed == seeds[0]:
                for t_plan in (0, 10):
                    for k in range(16):
                        x = xs[min(t_plan + k, n_steps)] + 0.05 * k
                        prow = {**base, "t": t_plan, "k": k, **dict(zip(QUAD_STATES, x))}
                        gam = 0.0 if ctrl == "nominal-kmpc" else 0.2 * k
                        prow.update({f"backoff_{i}": gam for i in range(task.P.shape[0])})
                        plans.append(prow)
    episodes_df = pd.DataFrame(episodes)
    write_csv_atomic(pd.concat(steps, ignore_index=True), out / "steps.csv")
    write_csv_atomic(episodes_df, out / "episodes.csv")
    write_csv_atomic(summarize(episodes_df), out / "summary.csv")
    write_csv_atomic(pd.DataFrame(plans), out / "plans.csv")
    return out


@pytest.fixture(scope="module")
def quad_dir(tmp_path_factory):
    return _synthetic_quadrotor(tmp_path_factory.mktemp("quad"))


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------
def md_table(text: str, heading: str) -> list[dict]:
    """The first markdown table after ``heading``, as a list of {header: cell}."""
    after = text.split(heading, 1)[1].splitlines()
    block = []
    for line in after:
        if line.startswith("|"):
            block.append(line)
        elif block:
            break
    cells = [[c.strip() for c in line.strip().strip("|").split(" | ")] for line in block]
    header, body = cells[0], cells[2:]
    return [dict(zip(header, row)) for row in body]


def nums(cell: str) -> list[float]:
    return [float("nan") if tok == "n/a" else float(tok)
            for tok in re.findall(r"n/a|-?inf|-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", cell)]


def close(printed: float, value: float) -> bool:
    value = float(value)
    if math.isnan(value) or math.isnan(printed):
        return math.isnan(value) and math.isnan(printed)
    if math.isinf(value) or math.isinf(printed):
        return value == printed
    return abs(printed - value) <= REL * abs(value) + 1e-12


def check_safety_table(text: str, summary: pd.DataFrame) -> int:
    rows = md_table(text, "## Safety and tracking")
    assert len(rows) == len(summary)
    checked = 0
    for row, (_, s) in zip(rows, summary.iterrows()):
        # labels may carry "(privileged: ...)" / "(unavoidable)" annotations after the name
        ctrl, scen = row["controller"].split(" (")[0], row["scenario"].split(" (")[0]   # annotations after the name
        assert (row["env"], ctrl, scen) == (s["env"], s["controller"], s["scenario"])
        for header, key, kind in report.SAFETY_COLUMNS:
            keys = (key,) if isinstance(key, str) else key
            if not all(k in summary.columns for k in keys):
                assert header not in row
                continue
            if "plans)" in row[header]:      # a rate over fewer than 20 plans: its count instead
                assert int(nums(row[header])[-1]) == int(s["tube_checked_plans"]) < report.MIN_COUNT
                continue
            got = nums(row[header])
            assert len(got) == len(keys), (header, row[header])
            for g, k in zip(got, keys):
                assert close(g, s[k]), (header, k, row[header], s[k])
                checked += 1
    return checked


def expected_pngs(folder, scenarios, kinds) -> list:
    return [folder / "figures" / f"{sc}_{k}.png" for sc in scenarios for k in kinds] + \
           [folder / "figures" / "solve_times.png"]


def _tube_scenarios(folder) -> list[str]:
    plans = pd.read_csv(folder / "plans.csv") if (folder / "plans.csv").stat().st_size > 1 else pd.DataFrame()
    return sorted(set(plans["scenario"])) if len(plans) else []


# ----------------------------------------------------------------------------
# report of a real (tiny) run
# ----------------------------------------------------------------------------
def test_expected_files(duffing_dir, duffing_report):
    assert duffing_report == duffing_dir / "report.md"
    for p in expected_pngs(duffing_dir, ("case1", "case2"), KINDS):
        assert p.is_file(), p
    text = duffing_report.read_text()
    for sc in ("case1", "case2"):
        tube = duffing_dir / "figures" / f"{sc}_tube.png"
        if sc in _tube_scenarios(duffing_dir):
            assert tube.is_file()
            assert f"figures/{sc}_tube.png" in text
        else:
            assert not tube.exists()
            assert f"No plan recorded for scenario `{sc}`" in text
    for p in (duffing_dir / "figures").glob("*.png"):
        assert f"figures/{p.name}" in text, p.name


def test_pngs_open_with_a_sensible_size(duffing_dir, duffing_report):
    pngs = sorted((duffing_dir / "figures").glob("*.png"))
    assert len(pngs) >= 7
    for p in pngs:
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200, (p.name, img.shape)
        assert img.shape[0] < 3000 and img.shape[1] < 3000, (p.name, img.shape)


def test_safety_numbers_equal_summary_csv(duffing_dir, duffing_report):
    summary = pd.read_csv(duffing_dir / "summary.csv")
    assert check_safety_table(duffing_report.read_text(), summary) >= 10 * len(summary)


def test_timing_numbers_equal_steps_csv(duffing_dir, duffing_report):
    steps = pd.read_csv(duffing_dir / "steps.csv")
    acted = steps[steps["wall_time_s"].notna()]
    assert len(acted) == len(steps) - steps["run_id"].nunique()   # the final row of each episode is out
    rows = md_table(duffing_report.read_text(), "## Solve times")
    assert {r["controller"] for r in rows} == {"nominal-kmpc", "rkmpc-paper"}
    for row in rows:
        g = acted[(acted["env"] == row["env"]) & (acted["controller"] == row["controller"])]
        assert int(row["steps"]) == len(g)
        for header, col in (("latency ms (min / mean / max)", "wall_time_s"),
                            ("solver time ms (min / mean / max)", "solver_time_s")):
            v = 1e3 * g[col].dropna()
            got = nums(row[header])
            for printed, exp in zip(got, (v.min(), v.mean(), v.max())):
                assert close(printed, exp), (row["controller"], header, printed, exp)
        upd = 1e3 * g["update_time_s"]
        cycle = 1e3 * g["wall_time_s"] + upd.fillna(0.0)
        for header, v in (("update ms (mean / max)", upd.dropna()), ("cycle ms (mean / max)", cycle)):
            for printed, exp in zip(nums(row[header]), (v.mean(), v.max())):
                assert close(printed, exp), (row["controller"], header, printed, exp)
    paper = {r["controller"]: nums(r["paper ms (min / mean / max)"]) for r in rows}
    assert paper["nominal-kmpc"] == [5, 12, 61]
    assert paper["rkmpc-paper"] == [12, 16, 324]
    assert "Table I, Duffing oscillator, RK-MPC" in duffing_report.read_text()


def test_header(duffing_dir, duffing_report):
    text = duffing_report.read_text()
    versions = yaml.safe_load((duffing_dir / "versions.json").read_text())
    assert text.startswith("# Report: tiny_duffing")
    assert "- seeds: 2 (0, 1)" in text
    assert "`rkmpc_bench/Duffing-v0`" in text
    assert "`config.yaml`" in text
    assert f"numpy {versions['packages']['numpy']}" in text
    src = versions["source"]                           # the code that ran: this checkout's commit
    assert src is None or (f"git commit `{src['git_commit']}`" in text and len(src["git_commit"]) == 40)
    assert "-3 <= x_p <= 0.75" in text and "-3 <= y_p <= 0.75" in text
    assert str(duffing_dir) not in text                # no absolute paths: the folder can move


def test_report_is_deterministic(duffing_copy):
    report.write_report(duffing_copy)
    first_md = (duffing_copy / "report.md").read_bytes()
    first = {p.name: p.read_bytes() for p in (duffing_copy / "figures").glob("*.png")}
    report.write_report(duffing_copy)
    assert (duffing_copy / "report.md").read_bytes() == first_md
    second = {p.name: p.read_bytes() for p in (duffing_copy / "figures").glob("*.png")}
    assert second.keys() == first.keys()
    for name in first:
        if name != "solve_times.png":
            assert first[name] == second[name], name


def test_tube_choice_is_a_robust_plan(duffing_dir):
    res = report.load_results(duffing_dir)
    info = report.task_info(res)
    assert info.lower == {"x_p": -3.0, "y_p": -3.0} and info.upper == {"x_p": 0.75, "y_p": 0.75}
    assert info.dt == pytest.approx(0.1)
    for sc in _tube_scenarios(duffing_dir):
        choice = report.choose_tube(res, info, sc)
        plans = res.plans[res.plans["scenario"] == sc]
        bcols = [c for c in plans if c.startswith("backoff_")]
        robust = set(plans.loc[(plans[bcols].abs() > 0).any(axis=1), "controller"])
        assert choice.robust == bool(robust)
        if robust:
            assert choice.controller in robust
        assert list(choice.realised["t"]) == list(range(choice.t_plan, choice.t_plan + len(choice.realised)))
        assert (choice.realised["run_id"] == choice.run_id).all()


def test_missing_plans_skips_the_tube(duffing_copy):
    (duffing_copy / "plans.csv").unlink()
    text = report.write_report(duffing_copy).read_text()
    assert "Tube figures skipped: plans.csv is missing" in text
    assert not list((duffing_copy / "figures").glob("*_tube.png"))
    (duffing_copy / "plans.csv").write_text("\n")           # what the runner writes when no plan was recorded
    text = report.write_report(duffing_copy).read_text()
    assert "Tube figures skipped: plans.csv is empty" in text


@pytest.mark.parametrize("missing", ["steps.csv", "summary.csv", "config.yaml", "episodes.csv"])
def test_missing_table_is_a_clear_error(duffing_copy, missing):
    (duffing_copy / missing).unlink()
    with pytest.raises(ValueError) as err:
        report.write_report(duffing_copy)
    assert missing in str(err.value) and str(duffing_copy) in str(err.value)


def test_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        report.write_report(tmp_path / "nope")


# ----------------------------------------------------------------------------
# compare
# ----------------------------------------------------------------------------
def test_compare_gives_the_union_of_rows(duffing_dir, duffing_copy, tmp_path):
    other = pd.read_csv(duffing_copy / "summary.csv").iloc[:3].copy()
    other["custom_metric"] = 0.9                             # a column only one folder has
    write_csv_atomic(other, duffing_copy / "summary.csv")
    out = tmp_path / "cmp" / "comparison.csv"
    table = report.compare([str(duffing_dir), duffing_copy], out)
    first = pd.read_csv(duffing_dir / "summary.csv")
    assert len(table) == len(first) + len(other)
    assert list(table.columns[:4]) == ["results_dir", "env", "controller", "scenario"]
    assert list(table["results_dir"]) == [str(duffing_dir)] * len(first) + [str(duffing_copy)] * len(other)
    assert set(first.columns) | {"custom_metric", "results_dir"} == set(table.columns)
    assert table["custom_metric"].isna().sum() == len(first)
    back = pd.read_csv(out)
    pd.testing.assert_frame_equal(back, table, check_dtype=False)


def test_compare_without_summary_is_a_clear_error(duffing_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"empty.*summary\.csv"):
        report.compare([duffing_dir, empty], tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()


# ----------------------------------------------------------------------------
# the quadrotor code path, on a synthetic folder
# ----------------------------------------------------------------------------
def test_quadrotor_report(quad_dir):
    text = report.write_report(quad_dir).read_text()
    for p in expected_pngs(quad_dir, ("hover",), ("states", "path3d", "violation", "tube")):
        assert p.is_file(), p
        img = mpimg.imread(p)
        assert img.shape[0] > 200 and img.shape[1] > 200
    assert not (quad_dir / "figures" / "hover_phase.png").exists()      # 12 states: no phase plane
    assert "median and 10-90% band" in text                                # 4 seeds > 3
    assert "-10 <= x <= 10" in text and "10 <= z <= 200" in text
    summary = pd.read_csv(quad_dir / "summary.csv")
    assert check_safety_table(text, summary) > 0
    viol = dict(zip(summary["controller"], summary["violation_run_rate"]))
    assert viol == {"nominal-kmpc": 1.0, "rkmpc-paper": 0.0}
    info = report.task_info(report.load_results(quad_dir))
    assert figures._plot_states_for(info, info.state_names) == ["x", "y", "z", "roll", "pitch", "yaw"]
    assert "Tube: the plan of `hover/rkmpc-paper/seed0` at step 0" in text


def test_unknown_env_still_reports(tmp_path):
    folder = _synthetic_quadrotor(tmp_path / "q", env_id="rkmpc_test/UnregisteredQuadrotor-v0", seeds=(0, 1))
    text = report.write_report(folder).read_text()
    assert "could not be instantiated" in text
    assert (folder / "figures" / "hover_states.png").is_file()
    assert (folder / "figures" / "hover_path3d.png").is_file()


def test_paper_rows_for_the_quadrotor_and_rkmpc():
    nominal = report_tables.paper_reference("rkmpc_bench/Quadrotor-v0", "nominal-kmpc")
    assert nominal[0] == (0.027, 0.036, 0.217)
    robust = report_tables.paper_reference("rkmpc_bench/Quadrotor-v0", "rkmpc")
    assert robust[0] == (0.062, 0.079, 1.184) and "`rkmpc`" in robust[1]
    assert report_tables.paper_reference("rkmpc_bench/Duffing-v0", "rkmpc-paper")[0] == (0.012, 0.016, 0.324)
    assert report_tables.paper_reference("rkmpc_bench/Duffing-v0", "zero") is None
    assert report_tables.paper_reference("other/Env-v0", "rkmpc") is None


# ----------------------------------------------------------------------------
# small pieces
# ----------------------------------------------------------------------------
def test_fmt():
    assert report.fmt(0.123456) == "0.1235"
    assert report.fmt(12345.6) == "1.235e+04"
    assert report.fmt(3.0) == "3"
    assert report.fmt(float("nan")) == "n/a"
    assert report.fmt(None) == "n/a"


def test_box_bounds_from_scaled_and_general_rows():
    P = np.array([[2.0, 0.0], [-1.0, 0.0], [0.0, -4.0], [1.0, 1.0], [1.0, 0.0]])
    q = np.array([3.0, 1.0, 8.0, 5.0, 2.0])
    lo, up, lo_row, up_row, other = report.box_bounds(P, q, ["a", "b"])
    assert up == {"a": 1.5} and up_row == {"a": (0, 2.0)}     # the tighter of rows 0 and 4
    assert lo == {"a": -1.0, "b": -2.0} and lo_row["b"] == (2, 4.0)
    assert other == 1


def test_cli(duffing_copy, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="rkmpc-bench")
    sub = parser.add_subparsers(dest="command", required=True)
    report.add_cli(sub)
    args = parser.parse_args(["report", str(duffing_copy)])
    assert args.func(args) == 0
    assert (duffing_copy / "report.md").is_file()
    out = tmp_path / "c.csv"
    args = parser.parse_args(["compare", str(duffing_copy), str(duffing_copy), "--output", str(out)])
    assert args.func(args) == 0
    assert len(pd.read_csv(out)) == 2 * len(pd.read_csv(duffing_copy / "summary.csv"))
    args = parser.parse_args(["report", str(tmp_path / "nope")])
    assert args.func(args) == 2
    assert "does not exist" in capsys.readouterr().err
