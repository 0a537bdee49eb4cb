"""``rkmpc-bench bench`` (rkmpc_bench/bench.py): it runs, records every solve, and its baseline is the same problem.

No timing is asserted here (the benchmark shows speed).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rkmpc_bench import load_config, make_env
from rkmpc_bench.controllers.mpc import solve_problem
from rkmpc_bench.data import collect


def test_rebuild_baseline_is_the_same_problem():
    from rkmpc_bench.bench import rebuild_problem

    exp = load_config("duffing_paper")
    env = make_env(exp)
    sc = exp.scenarios[0]
    ds = collect(env, exp.data.trajectories, exp.data.steps, 0, reset_options=sc.reset_options(),
                 action_scale=exp.data.action_scale)
    c = next(s for s in exp.controllers if s.label == "rkmpc").make().fit(ds)
    obs, _ = env.reset(seed=0, options=sc.reset_options())
    c.reset(np.asarray(obs, dtype=float), env.unwrapped.task)
    x = np.asarray(obs, dtype=float)
    for _ in range(3):
        x, *_ = env.step(np.asarray(c.act(x), dtype=np.float32))
        x = np.asarray(x, dtype=float)
    env.close()
    st, _ = solve_problem(c.problem_, "CLARABEL", {})
    u_ref, v_ref = c.U_.value.copy(), c.problem_.value
    fresh = rebuild_problem(c.problem_)
    assert not fresh.parameters()
    fresh.solve(solver="CLARABEL")
    assert fresh.status == st
    np.testing.assert_allclose(c.U_.value, u_ref, atol=1e-6)
    assert fresh.value == pytest.approx(v_ref, rel=1e-6)


def test_bench_hands_the_oracle_its_true_model():
    """The shipped duffing_paper lists the privileged oracle-nmpc: the bench, like the runner, gives it the model."""
    from rkmpc_bench.bench import run_bench

    df = run_bench("duffing_paper", seeds=1, steps=3, controllers=["nominal-kmpc", "oracle-nmpc"], extra=())
    assert list(df.controller) == ["nominal-kmpc", "oracle-nmpc"] and (df.steps > 0).all()


def test_bench_runs_and_reports():
    from rkmpc_bench.bench import check_goals, format_report, run_bench

    df = run_bench("duffing_paper", seeds=1, steps=4, controllers=["nominal-kmpc", "rkmpc-qp"])
    # names select every variant
    assert set(df.controller) == {"nominal-kmpc", "nominal-kmpc-daqp", "rkmpc-qp", "rkmpc-qp-daqp"}
    assert df.set_index("controller").solver.to_dict() == {"nominal-kmpc": "ECOS", "nominal-kmpc-daqp": "DAQP",
                                                           "rkmpc-qp": "OSQP", "rkmpc-qp-daqp": "DAQP"}
    assert df.set_index("controller").robust.to_dict() == {"nominal-kmpc": False, "nominal-kmpc-daqp": False,
                                                           "rkmpc-qp": True, "rkmpc-qp-daqp": True}
    for col in ("first_ms", "wall_median_ms", "wall_p95_ms", "solver_mean_ms", "overhead", "speedup",
                "baseline_mean_ms", "max_over_median", "cpu", "cpu_count", "cvxpy", "update_mean_ms",
                "cycle_mean_ms"):
        assert col in df
    # the online learning is timed apart (around observe), the cycle is latency + update
    byc = df.set_index("controller")
    assert byc.loc["rkmpc-qp", "update_mean_ms"] > 0 and byc.loc["nominal-kmpc", "update_mean_ms"] >= 0
    assert np.isfinite(byc.loc["nominal-kmpc", "update_mean_ms"])
    assert byc.loc["rkmpc-qp", "cycle_mean_ms"] == pytest.approx(byc.loc["rkmpc-qp", "wall_mean_ms"]
                                                                  + byc.loc["rkmpc-qp", "update_mean_ms"])
    assert df.native.all()          # every solve went through the numeric layer
    agree = df.set_index("controller").baseline_status_agree
    assert agree["nominal-kmpc"] == 1.0
    # rkmpc-qp's OSQP runs under a 500-iteration budget: a warm and a cold start can end on either side
    assert agree["rkmpc-qp"] >= 0.75
    assert "machine:" in format_report(df)
    assert len(check_goals(df)) >= 4


def test_bench_records_the_cvxpy_formulation_too():
    from rkmpc_bench.bench import run_bench

    exp = load_config("duffing_paper")
    spec = next(s for s in exp.controllers if s.label == "nominal-kmpc")
    exp = replace(exp, controllers=(replace(spec, params={**spec.params, "formulation": "cvxpy"}),))
    df = run_bench(exp, seeds=1, steps=3, extra=())
    row = df.set_index("controller").loc["nominal-kmpc"]
    assert not row.native and row.solver == "ECOS" and row.solves_per_step == 1.0


def test_bench_times_a_controller_without_problems():
    """A controller with no CVXPY problem (here the open loop) is timed around act, with no solver figures."""
    from rkmpc_bench.bench import check_goals, format_report, run_bench
    from rkmpc_bench.config import ControllerSpec

    exp = load_config("duffing_paper")
    exp = replace(exp, controllers=(ControllerSpec(name="zero", label="zero"),))
    df = run_bench(exp, seeds=1, steps=3, extra=())
    row = df.set_index("controller").loc["zero"]
    assert row.steps == 2 * 2 and row.solver_mean_ms == 0.0 and not row.robust
    assert np.isfinite(row.wall_mean_ms) and np.isnan(row.overhead)
    assert not any(goal.startswith("zero:") for goal, _, _ in check_goals(df))   # no solver goals for it
    assert "zero" in format_report(df)


def test_bench_cli_writes_the_step_table_without_a_summary_file(tmp_path, capsys):
    """``--steps-output`` alone writes the per-step table (it used to be written only with ``-o``)."""
    import pandas as pd

    from rkmpc_bench.cli import main

    out = tmp_path / "steps.csv"
    assert main(["bench", "duffing_paper", "--seeds", "1", "--steps", "3", "--controllers", "nominal-kmpc-daqp",
                 "--no-baseline", "--no-progress", "--steps-output", str(out)]) == 0
    steps = pd.read_csv(out)
    assert set(steps.controller) == {"nominal-kmpc-daqp"} and len(steps) == 2 * 3   # 2 cases x 3 steps
    assert "goals:" in capsys.readouterr().out
