"""Summary metrics (rkmpc_bench.metrics): the Wilson interval, CVaR, the failure rate, the RMSE columns."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from rkmpc_bench.metrics import cvar, failures, summarize, wilson_interval
from rkmpc_bench.sweep import summarize_sweep


def _wilson_by_formula(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The score interval written out (Wilson 1927): (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


# Newcombe, R. G. (1998), "Two-sided confidence intervals for the single proportion: comparison of seven
# methods", Statistics in Medicine 17, 857-872, Table II, method 3 (the score method without continuity
# correction, i.e. Wilson's), 95% intervals printed to 4 decimals.
NEWCOMBE_TABLE_II = [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
]


@pytest.mark.parametrize("k, n, lo, hi", NEWCOMBE_TABLE_II)
def test_wilson_interval_matches_newcombe_1998(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)            # the published 4 decimals
    assert got == pytest.approx(_wilson_by_formula(k, n), abs=1e-12)


def test_wilson_interval_edges():
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    lo, hi = wilson_interval(5, 5)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(_wilson_by_formula(5, 5)[0])
    assert wilson_interval(3, 10, confidence=0.99)[1] > wilson_interval(3, 10)[1]


def test_cvar_half_tail_by_hand():
    # even n: the mean of the larger half
    assert cvar([0.1, 0.4, 0.2, 0.3]) == pytest.approx((0.4 + 0.3) / 2)
    # odd n: the tail holds 1.5 of the 3 values; the edge value 0.2 counts with weight 0.5
    assert cvar([0.3, 0.1, 0.2]) == pytest.approx((0.3 + 0.5 * 0.2) / 1.5)
    # n = 5, alpha = 0.5: 2.5 values: 5, 4 and half of 3
    assert cvar([1, 2, 3, 4, 5]) == pytest.approx((5 + 4 + 0.5 * 3) / 2.5)
    assert cvar([0.7]) == pytest.approx(0.7)
    assert cvar([1.0, 2.0, 3.0, 4.0], alpha=0.25) == pytest.approx(4.0)
    assert cvar([1.0, 2.0, 3.0, 4.0], alpha=1.0) == pytest.approx(2.5)        # the whole mean
    assert cvar([0.2, float("nan"), 0.4]) == pytest.approx(0.4)                 # NaN dropped, n = 2
    assert cvar([0.2, float("inf")]) == float("inf")                            # a diverged run dominates
    assert math.isnan(cvar([]))
    with pytest.raises(ValueError, match="alpha"):
        cvar([1.0], alpha=0.0)


def _episodes(rows) -> pd.DataFrame:
    base = {"env": "e", "controller": "c", "scenario": "s", "privileged": False, "uncertainty": "none", "steps": 10,
            "max_violation": 0.0, "min_margin": 0.1, "near_bound_time_s": 0.0, "final_error": 0.1,
            "reached_target": True, "infeasible_steps": 0, "fallback_steps": 0, "wall_time_mean_s": 1e-3,
            "wall_time_max_s": 2e-3, "solver_time_mean_s": 1e-3, "error": "", "terminated": False}
    return pd.DataFrame([{**base, "seed": i, **r} for i, r in enumerate(rows)])


RUNS = [
    {"violating_steps": 0, "rms_error": 0.1},                                   # fine
    {"violating_steps": 3, "rms_error": 0.4, "max_violation": 0.2},           # violated
    {"violating_steps": 0, "rms_error": 0.3, "terminated": True},             # diverged without a violation
    {"violating_steps": np.nan, "rms_error": np.nan, "error": "RuntimeError: boom"},   # raised
]


def test_failures_are_errors_violations_and_terminations():
    assert failures(_episodes(RUNS)).tolist() == [False, True, True, True]


def test_summary_failure_rate_and_rmse_columns(tmp_path):
    row = summarize(_episodes(RUNS)).iloc[0]
    assert row["runs"] == 4 and row["failed_runs"] == 1
    assert row["failures"] == 3 and row["failure_rate"] == pytest.approx(0.75)
    assert (row["failure_rate_lo"], row["failure_rate_hi"]) == pytest.approx(wilson_interval(3, 4))
    assert row["violation_run_rate"] == pytest.approx(1 / 3)                   # among the 3 runs without an error
    ok = np.array([0.1, 0.4, 0.3])
    assert row["rms_error_mean"] == pytest.approx(ok.mean())
    assert row["rms_error_std"] == pytest.approx(ok.std())                     # ddof = 0
    assert row["rms_error_cvar50"] == pytest.approx((0.4 + 0.5 * 0.3) / 1.5)
    # the same from the table as read back from CSV ("True"/"False" strings, empty error cells)
    path = tmp_path / "episodes.csv"
    _episodes(RUNS).to_csv(path, index=False)
    again = summarize(pd.read_csv(path)).iloc[0]
    for col in ("failures", "failure_rate", "rms_error_mean", "rms_error_std", "rms_error_cvar50"):
        assert again[col] == pytest.approx(row[col]), col


def test_failure_rate_equals_violation_run_rate_without_errors_or_terminations():
    runs = [{"violating_steps": v, "rms_error": 0.1 * (i + 1)} for i, v in enumerate((0, 2, 0, 1, 0))]
    row = summarize(_episodes(runs)).iloc[0]
    assert row["failure_rate"] == pytest.approx(row["violation_run_rate"]) == pytest.approx(2 / 5)
    assert row["rms_error_cvar50"] == pytest.approx((0.5 + 0.4 + 0.5 * 0.3) / 2.5)


def test_sweep_summary_has_the_same_columns():
    eps = pd.concat([_episodes(RUNS).assign(point_id="p0", **{"data.steps": 6}),
                     _episodes(RUNS[:2]).assign(point_id="p1", **{"data.steps": 12})], ignore_index=True)
    table = summarize_sweep(eps, ["data.steps"])
    assert list(table["failures"]) == [3, 1]
    assert table["rms_error_cvar50"].tolist() == pytest.approx([(0.4 + 0.5 * 0.3) / 1.5, 0.4])


def test_timing_metrics_cycle_and_deadline_misses_by_hand():
    """Cycle = latency + update; a miss is a cycle over dt (or over deadline_fraction * dt)."""
    from rkmpc_bench.metrics import timing_metrics

    acted = pd.DataFrame({"wall_time_s": [0.004, 0.002, 0.011, 0.0005],
                          "update_time_s": [0.0, 0.0015, 0.0, 0.0090],
                          "cpu_time_s": [0.003, 0.002, 0.010, 0.0005]})
    out = timing_metrics(acted, dt=0.01, deadline_fraction=0.3)
    cycle = np.array([0.004, 0.0035, 0.011, 0.0095])
    assert out["cycle_time_mean_s"] == pytest.approx(cycle.mean())
    assert out["cycle_time_max_s"] == pytest.approx(0.011)
    assert out["update_time_mean_s"] == pytest.approx(0.002625)
    assert out["cpu_time_mean_s"] == pytest.approx(0.003875)
    assert (out["deadline_misses"], out["deadline_miss_rate"]) == (1, 0.25)          # 11 ms > 10 ms
    assert (out["deadline_misses_frac"], out["deadline_miss_rate_frac"]) == (4, 1.0)  # all > 3 ms
    # the update makes misses of its own: latencies 2 and 0.5 ms fit in 3 ms, their cycles do not
    out = timing_metrics(acted.assign(update_time_s=0.0), dt=0.01, deadline_fraction=0.3)
    assert out["deadline_misses_frac"] == 2


def test_timing_metrics_without_dt_or_columns_are_nan_not_zero():
    from rkmpc_bench.metrics import timing_metrics

    out = timing_metrics(pd.DataFrame({"wall_time_s": [0.001, 0.002]}), dt=float("nan"))
    assert math.isnan(out["deadline_miss_rate"]) and math.isnan(out["update_time_mean_s"])
    assert math.isnan(out["cpu_time_mean_s"])
    assert out["cycle_time_mean_s"] == pytest.approx(0.0015)   # an unknown update counts as none


@pytest.mark.parametrize("bad", [0, -0.1, 1.5, "fast"])
def test_deadline_fraction_is_checked_before_any_work(bad):
    from rkmpc_bench.config import ConfigError, parse_experiment

    raw = {"env": "rkmpc_bench/Duffing-v0", "deadline_fraction": bad,
           "controllers": [{"name": "zero"}], "scenarios": [{"name": "a", "initial_state": [0.0, 0.0]}]}
    with pytest.raises(ConfigError, match="deadline_fraction"):
        parse_experiment(raw)
