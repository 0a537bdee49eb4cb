"""From per-step rows to per-episode rows to the summary table.

Plain functions on pandas/numpy data. Definitions (documented in the README's
schema section):

* a step *violates* when ``max_i (P x_t - q)_i > violation_tol``; only the
  closed-loop states ``x_1 .. x_T`` count (``x_0`` is given);
* ``max_violation`` = ``max(0, max_t max_i (P x_t - q)_i)``;
* ``final_error`` = ``||x_T - target||``; ``rms_error`` =
  ``sqrt(mean_{t=1..T} ||x_t - target||^2)``;
* ``reached_target`` = ``final_error < reach_tol``;
* ``infeasible_steps``: steps whose main problem was not solved (any status
  but optimal / optimal_inaccurate); ``fallback_steps``: steps whose action came
  from a fallback;
* over seeds (:func:`summarize`): rates with Wilson intervals
  (:func:`wilson_interval`), the RMSE's mean, standard deviation and
  CVaR(0.5) (:func:`cvar`), and the failure rate (:func:`failures`).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rkmpc_bench.controllers.base import SOLVED_STATUSES

__all__ = ["episode_metrics", "summarize", "TIMING_COLUMNS", "wilson_interval", "cvar", "failures", "tracking_cost",
           "tube_metrics", "certified_metrics", "timing_metrics", "apply_certificates", "warning_counts"]

#: Columns that legitimately differ between two runs of the same config and seed.
TIMING_COLUMNS = (
    "wall_time_s", "solver_time_s", "update_time_s", "update_time_mean_s", "wall_time_min_s", "wall_time_mean_s", "wall_time_p95_s",
    "wall_time_max_s", "solver_time_mean_s", "solver_time_max_s", "fit_time_s",
    "wall_time_mean_ms", "wall_time_max_ms", "solver_time_mean_ms", "wall_time_p95_ms", "first_step_wall_time_s",
    "cpu_time_s", "cpu_time_mean_s", "cycle_time_mean_s", "cycle_time_max_s", "deadline_miss_rate",
    "deadline_miss_rate_frac", "deadline_misses", "deadline_misses_frac",
)


def episode_metrics(steps: pd.DataFrame, violation_tol: float, reach_tol: float,
                    margin_tol: float = 0.05, dt: float = float("nan"), deadline_fraction: float = 0.1) -> dict:
    """Per-episode figures from the step rows of one episode (rows t = 0..T, see runner).

    Timing (:func:`timing_metrics`): the latency (``wall_time_*``, around
    ``act``), the update (``update_time_mean_s``, around ``observe``), their
    sum per step, the *cycle* (``cycle_time_*``), and the deadline misses:
    ``deadline_miss_rate`` is the share of acted steps whose cycle exceeds
    the task's sampling time ``dt``, ``deadline_miss_rate_frac`` the share
    exceeding ``deadline_fraction * dt`` (the budget of an MPC sharing its
    computer; the config's ``deadline_fraction``). The cycle, not the latency
    alone, is what must fit: the runner learns from ``x_t`` before it acts on it.

    ``min_margin`` is the smallest distance to any state bound over the
    closed loop (``-max_t max_i (P x_t - q)_i``; negative when violated, exact
    distance for unit-norm rows such as boxes); ``near_bound_steps`` counts
    the steps within ``margin_tol`` of a bound (violating ones included) and
    ``near_bound_time_s`` is that count times ``dt``: whether the
    constraints were ever at stake.
    """
    closed = steps[steps["t"] > 0]
    acted = steps[steps["t"] < steps["t"].max()] if len(steps) > 1 else steps.iloc[0:0]
    viol = closed["violation"].to_numpy(float)
    err = closed["tracking_error"].to_numpy(float)
    wall = acted["wall_time_s"].to_numpy(float)
    solv = acted["solver_time_s"].to_numpy(float)
    has = len(closed) > 0
    final_error = float(err[-1]) if has else float("nan")
    return {
        "steps": int(len(closed)),
        "max_violation": float(max(0.0, viol.max())) if has else float("nan"),
        "violating_steps": int(np.sum(viol > violation_tol)),
        "violation_rate": float(np.mean(viol > violation_tol)) if has else float("nan"),
        "min_margin": float(-viol.max()) if has else float("nan"),
        "near_bound_steps": int(np.sum(viol > -margin_tol)),
        "near_bound_time_s": float(np.sum(viol > -margin_tol) * dt),
        "final_error": final_error,
        "rms_error": float(np.sqrt(np.mean(err ** 2))) if has else float("nan"),
        "reached_target": bool(has and final_error < reach_tol),
        "wall_time_min_s": float(wall.min()) if wall.size else float("nan"),
        "wall_time_mean_s": float(wall.mean()) if wall.size else float("nan"),
        "wall_time_p95_s": float(np.percentile(wall, 95)) if wall.size else float("nan"),
        "wall_time_max_s": float(wall.max()) if wall.size else float("nan"),
        "solver_time_mean_s": float(np.nanmean(solv)) if solv.size and np.any(np.isfinite(solv)) else float("nan"),
        "solver_time_max_s": float(np.nanmax(solv)) if solv.size and np.any(np.isfinite(solv)) else float("nan"),
        # the online learning part of the step (StepStats.update_time_s); NaN for tables without the column
        **timing_metrics(acted, dt, deadline_fraction),
        "infeasible_steps": int((~acted["status"].isin(SOLVED_STATUSES)).sum()),
        "fallback_steps": int(acted["fallback"].astype(bool).sum()),
        **certified_metrics(steps, violation_tol),
        **tube_metrics(steps),
    }


def timing_metrics(acted: pd.DataFrame, dt: float, deadline_fraction: float = 0.1) -> dict:
    """Update, CPU, cycle and deadline figures of one episode's acted steps (see :func:`episode_metrics`).

    NaN where the table lacks the column (tables written before it existed)
    or, for the deadline rates, where ``dt`` is unknown.
    """
    nan = float("nan")

    def col(name):
        return acted[name].to_numpy(float) if name in acted else np.full(len(acted), nan)

    wall, update, cpu = col("wall_time_s"), col("update_time_s"), col("cpu_time_s")
    cycle = wall + np.nan_to_num(update, nan=0.0)
    ok = np.isfinite(cycle)
    out = {
        "update_time_mean_s": float(np.nanmean(update)) if np.any(np.isfinite(update)) else nan,
        "cpu_time_mean_s": float(np.nanmean(cpu)) if np.any(np.isfinite(cpu)) else nan,
        "cycle_time_mean_s": float(cycle[ok].mean()) if ok.any() else nan,
        "cycle_time_max_s": float(cycle[ok].max()) if ok.any() else nan,
    }
    known = ok.any() and np.isfinite(dt) and dt > 0
    for suffix, budget in (("", dt), ("_frac", deadline_fraction * dt)):
        misses = int(np.sum(cycle[ok] > budget)) if known else 0
        out[f"deadline_misses{suffix}"] = misses
        out[f"deadline_miss_rate{suffix}"] = misses / int(ok.sum()) if known else nan
    return out


def certified_metrics(steps: pd.DataFrame, violation_tol: float) -> dict:
    """Certified-step accounting of one episode.

    ``certified_rate``: share of acted steps whose action came from a robust
    layer with a calibrated tube (the step row's ``certified``);
    ``violations_certified`` / ``violations_uncertified``: violating states
    ``x_{t+1}`` counted by whether the step ``t`` that chose ``u_t`` was certified.
    """
    nan = float("nan")
    if "certified" not in steps or len(steps) < 2:
        return {"certified_rate": nan, "violations_certified": 0, "violations_uncertified": 0}
    cert = steps["certified"].fillna(False).astype(bool).to_numpy()[:-1]
    viol = steps["violation"].to_numpy(float)[1:] > violation_tol
    return {"certified_rate": float(cert.mean()), "violations_certified": int(np.sum(viol & cert)),
            "violations_uncertified": int(np.sum(viol & ~cert))}


def tube_metrics(steps: pd.DataFrame) -> dict:
    """Tube validity on the true system of one episode (:mod:`rkmpc_bench.tube_check`).

    ``tube_checked_plans``: plans checked; ``tube_valid_rate``: share of the
    checked ``(plan, k)`` at which the back-offs held on every row;
    ``tube_valid_plans``: share of checked plans inside at every ``k``;
    ``tube_worst_ratio``: the largest true deviation over back-off. NaN when no
    plan was checked (no true model, or no plan claimed a tube).
    """
    nan = float("nan")
    if "tube_checked" not in steps:
        return {"tube_checked_plans": 0, "tube_valid_rate": nan, "tube_valid_plans": nan, "tube_worst_ratio": nan}
    checked = steps[steps["tube_checked"].fillna(False).astype(bool)]
    if not len(checked):
        return {"tube_checked_plans": 0, "tube_valid_rate": nan, "tube_valid_plans": nan, "tube_worst_ratio": nan}
    k_checked = float(checked["tube_k_checked"].sum())
    ratio = pd.to_numeric(checked["tube_worst_ratio"], errors="coerce")
    return {
        "tube_checked_plans": int(len(checked)),
        "tube_valid_rate": float(checked["tube_k_inside"].sum() / k_checked) if k_checked else nan,
        "tube_valid_plans": float(checked["tube_valid"].astype(bool).mean()),
        "tube_worst_ratio": float(ratio.max()) if ratio.notna().any() else nan,
    }


def tracking_cost(X, U, target, Q, R) -> float:
    """The benchmark's tracking cost ``J`` of one trajectory (:class:`rkmpc_bench.config.CostSpec`).

    ``J = sum_{t=0}^{T-1} (x_{t+1} - target)' Q (x_{t+1} - target) + u_t' R u_t``
    with ``X`` the states ``x_0..x_T`` (shape ``(T + 1, n)``) and ``U`` the
    applied actions ``u_0..u_{T-1}`` (shape ``(T, m)``). The same function
    scores the closed loop of every controller and the certificates' oracle
    trajectory, so ``cost_regret = J / J_oracle - 1`` compares like with like.
    """
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float).reshape(X.shape[0] - 1, -1)
    E = X[1:] - np.asarray(target, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.einsum("ti,ij,tj->", E, Q, E) + np.einsum("ti,ij,tj->", U, R, U))


def apply_certificates(episodes: pd.DataFrame, scenarios: pd.DataFrame) -> pd.DataFrame:
    """Per-episode yardsticks from the scenario certificates (:mod:`rkmpc_bench.certify`).

    For each episode of a scenario with certificate ``v*`` (``min_violation``)
    and oracle cost ``J*``:

    * ``excess_violation = max(0, max_violation - max(v*, 0))``: the part of
      the worst violation that no controller was forced into (the worst
      violation itself when a safe path exists);
    * ``cost_regret = J / J* - 1`` with the episode's ``tracking_cost`` ``J``
      (negative only within the certificate's solver tolerance, or when a
      controller was allowed a larger violation than ``max(v*, 0)``);
    * ``unavoidable``: ``v* > 0`` (no input sequence keeps the true system safe).

    Episodes of scenarios without a certificate get NaN.
    """
    out = episodes.copy()
    nan = float("nan")
    if scenarios is None or not len(scenarios):
        vstar = jstar = pd.Series(nan, index=out.index)
    else:
        cert = scenarios.drop_duplicates("scenario").set_index("scenario")
        vstar = out["scenario"].map(pd.to_numeric(cert["min_violation"], errors="coerce")).astype(float)
        jstar = out["scenario"].map(pd.to_numeric(cert["oracle_cost"], errors="coerce")).astype(float)
    mv = pd.to_numeric(out["max_violation"], errors="coerce")
    out["excess_violation"] = np.where(vstar.notna(), np.maximum(0.0, mv - np.maximum(vstar, 0.0)), nan)
    cost = pd.to_numeric(out.get("tracking_cost", pd.Series(nan, index=out.index)), errors="coerce")
    with np.errstate(divide="ignore", invalid="ignore"):
        out["cost_regret"] = np.where(jstar > 0, cost / jstar - 1.0, nan)
    out["scenario_min_violation"] = vstar
    out["unavoidable"] = np.where(vstar.notna(), vstar > 0, None)
    return out


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n`` (95% by default).

    Computed by :mod:`scipy.stats` (``binomtest(successes, n).proportion_ci(confidence_level=confidence,
    method="wilson")``, the score interval without continuity correction).

    Parameters
    ----------
    successes : int
        Number of successes, ``0 <= successes <= n``.
    n : int
        Number of trials.
    confidence : float
        Confidence level in ``(0, 1)``.

    Returns
    -------
    (lo, hi) : tuple of float
        The interval's ends, inside ``[0, 1]``; ``(nan, nan)`` when ``n == 0``.
    """
    if n == 0:
        return float("nan"), float("nan")
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def cvar(values, alpha: float = 0.5) -> float:
    """Upper-tail conditional value at risk: the mean of the worst (largest) ``alpha`` share of ``values``.

    Each of the ``n`` values carries weight ``1/n``; the tail is the largest
    ``alpha * n`` of that weight. With the values sorted in decreasing order,
    ``x_(1) >= x_(2) >= ...``, ``k = floor(alpha * n)`` and ``f = alpha * n - k``,

    ``CVaR_alpha = (x_(1) + ... + x_(k) + f * x_(k+1)) / (alpha * n)``,

    so the value on the tail's edge counts with the fraction ``f`` of its
    weight that lies in the tail. For ``alpha = 0.5``: with an even ``n`` the
    mean of the larger half; with ``n = 3``, ``(x_(1) + 0.5 x_(2)) / 1.5``; with
    ``n = 1``, the value itself.

    safe-control-gym's ``compute_cvar(data, alpha, lower_range=False)`` (its
    ``worst_case_rmse_at_0.5`` metric) is the mean of the largest
    ``int(alpha * n)`` values (all of them when that is 0): the same number
    for an even ``n`` and for ``n = 1``; for an odd ``n >= 3`` it leaves the
    edge value out.

    Parameters
    ----------
    values : array_like
        The sample (NaN entries are dropped; ``inf`` is kept, so one diverged
        run makes the tail ``inf``).
    alpha : float
        Tail share in ``(0, 1]``.

    Returns
    -------
    float
        NaN when no value is left.
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha: expected a share in (0, 1], got {alpha!r}")
    x = pd.to_numeric(pd.Series(np.asarray(values, dtype=object).ravel()), errors="coerce").dropna()
    x = np.sort(x.to_numpy(float))[::-1]
    if not x.size:
        return float("nan")
    mass = alpha * x.size
    k = int(np.floor(mass))
    frac = mass - k
    total = x[:k].sum() + (frac * x[k] if frac > 0 else 0.0)
    return float(total / mass)


def _flags(values: pd.Series) -> pd.Series:
    """Booleans from a column that may hold bools, 0/1 or their CSV spellings ("True", "false"); NaN is False."""
    if values.dtype == bool:
        return values
    return values.map(lambda v: str(v).strip().lower() in ("true", "1", "1.0"))


def failures(episodes: pd.DataFrame) -> pd.Series:
    """Which runs *failed* in the sense of :func:`summarize`'s ``failure_rate`` (one bool per row).

    A run fails when it raised (a non-empty ``error``: it has no complete
    episode), violated a constraint at some step (``violating_steps > 0``,
    i.e. ``max_i (P x_t - q)_i > violation_tol`` for some ``t >= 1``), or was
    ended early by the env (``terminated``: a diverged or non-finite state,
    a quadrotor below the ground).

    Parameters
    ----------
    episodes : DataFrame
        Rows of ``episodes.csv``; ``error`` and ``terminated`` may be missing
        (then they count as no error / not terminated).

    Returns
    -------
    Series of bool
        Aligned with ``episodes``.
    """
    err = episodes["error"].fillna("").astype(str) != "" if "error" in episodes else False
    viol = pd.to_numeric(episodes["violating_steps"], errors="coerce").fillna(0) > 0
    term = _flags(episodes["terminated"]) if "terminated" in episodes else False
    return (viol | err | term).astype(bool)


def weighted_mean(values, weights) -> float:
    """Mean of the non-NaN ``values`` weighted by ``weights`` (NaN when no weight is left)."""
    v = pd.to_numeric(values, errors="coerce")
    w = pd.to_numeric(weights, errors="coerce").fillna(0)[v.notna()]
    return float((v[v.notna()] * w).sum() / w.sum()) if w.sum() > 0 else float("nan")


def summarize(episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per env x controller x scenario over seeds.

    Rates over runs are over the runs that did not fail with an error
    (``runs - failed_runs``), except ``failure_rate``. Beside this suite's own
    figures the row has those that safe-control-gym's ``MetricExtractor``
    reports (``compute_metrics``: ``average_rmse``, ``rmse_std``,
    ``worst_case_rmse_at_0.5``, ``failure_rate``), defined as there except
    where noted:

    * ``rms_error_mean`` / ``rms_error_std``: mean and population standard
      deviation (``ddof=0``, as numpy's ``std`` there) over the runs of the
      episode RMSE ``rms_error = sqrt(mean_{t=1..T} ||x_t - target||^2)``
      (:func:`episode_metrics`). safe-control-gym's episode RMSE is the same
      root of the mean over the episode's steps of the squared state error to
      the goal (its ``info["mse"]``, which may weight the state components;
      here every component has weight 1);
    * ``rms_error_cvar50``: :func:`cvar` with ``alpha = 0.5`` of the runs'
      ``rms_error`` (over seeds): the mean of the worst half, the edge run
      with fractional weight when the count is odd (safe-control-gym then
      leaves it out, see :func:`cvar`);
    * ``failures`` / ``failure_rate`` (with ``failure_rate_lo`` /
      ``failure_rate_hi``, a Wilson interval): the runs that failed
      (:func:`failures`: an error, a constraint violation at some step, or an
      early termination by the env) over *all* runs. safe-control-gym's
      failure rate is the share of episodes with any constraint violation; its
      episodes cannot raise. ``violation_run_rate`` counts the violating runs
      among the runs without an error only, so the two agree when no run
      raised or was terminated without violating a constraint, and
      ``failure_rate >= violation_run_rate * (runs - failed_runs) / runs``.
    """
    rows = []
    keys = ["env", "controller", "scenario"]
    for key, grp in episodes.groupby(keys, sort=False):
        unc = grp["uncertainty"].iloc[0] if "uncertainty" in grp else "none"
        ok = grp[grp["error"].fillna("") == ""]
        n = len(ok)
        violating = int((ok["violating_steps"] > 0).sum())
        reached = int(ok["reached_target"].astype(bool).sum())
        failed = int(failures(grp).sum())
        v_lo, v_hi = wilson_interval(violating, n)
        r_lo, r_hi = wilson_interval(reached, n)
        f_lo, f_hi = wilson_interval(failed, len(grp))
        rmse = pd.to_numeric(ok["rms_error"], errors="coerce")
        total_steps = ok["steps"].sum()
        row = dict(zip(keys, key))
        row["privileged"] = bool(grp["privileged"].fillna(False).astype(bool).any()) if "privileged" in grp else False
        row["uncertainty"] = unc
        row.update({
            "runs": int(len(grp)),
            "failed_runs": int(len(grp) - n),
            "violating_runs": violating,
            "violation_run_rate": violating / n if n else float("nan"),
            "violation_run_rate_lo": v_lo,
            "violation_run_rate_hi": v_hi,
            "violation_step_rate": float(ok["violating_steps"].sum() / total_steps) if total_steps else float("nan"),
            "max_violation_mean": float(ok["max_violation"].mean()),
            "max_violation_max": float(ok["max_violation"].max()),
            "min_margin_min": float(ok["min_margin"].min()),
            "min_margin_median": float(ok["min_margin"].median()),
            "near_bound_time_mean_s": float(ok["near_bound_time_s"].mean()) if "near_bound_time_s" in ok else float("nan"),
            "reached_runs": reached,
            "reached_target_rate": reached / n if n else float("nan"),
            "reached_target_rate_lo": r_lo,
            "reached_target_rate_hi": r_hi,
            "final_error_mean": float(ok["final_error"].mean()),
            "final_error_median": float(ok["final_error"].median()),
            "rms_error_mean": float(rmse.mean()),
            "rms_error_std": float(rmse.std(ddof=0)),
            "rms_error_cvar50": cvar(rmse, 0.5),
            "failures": failed,
            "failure_rate": failed / len(grp),
            "failure_rate_lo": f_lo,
            "failure_rate_hi": f_hi,
            "infeasible_step_rate": float(ok["infeasible_steps"].sum() / total_steps) if total_steps else float("nan"),
            "fallback_step_rate": float(ok["fallback_steps"].sum() / total_steps) if total_steps else float("nan"),
            "wall_time_mean_s": float(ok["wall_time_mean_s"].mean()),
            "wall_time_max_s": float(ok["wall_time_max_s"].max()),
            "solver_time_mean_s": float(ok["solver_time_mean_s"].mean()),
            "update_time_mean_s": (float(ok["update_time_mean_s"].mean()) if "update_time_mean_s" in ok
                                   else float("nan")),
        })
        if "cycle_time_mean_s" in ok:
            row["cycle_time_mean_s"] = float(ok["cycle_time_mean_s"].mean())
            row["cycle_time_max_s"] = float(ok["cycle_time_max_s"].max())
            acted_steps = ok["steps"].sum()
            for suffix in ("", "_frac"):
                rates = pd.to_numeric(ok[f"deadline_miss_rate{suffix}"], errors="coerce")
                row[f"deadline_miss_rate{suffix}"] = (float(ok[f"deadline_misses{suffix}"].sum() / acted_steps)
                                                      if acted_steps and rates.notna().any() else float("nan"))
        if "certified_rate" in ok:
            row["certified_rate"] = weighted_mean(ok["certified_rate"], ok["steps"])
            row["violations_certified"] = int(ok["violations_certified"].sum())
            row["violations_uncertified"] = int(ok["violations_uncertified"].sum())
        if "tracking_cost" in ok:
            cost = pd.to_numeric(ok["tracking_cost"], errors="coerce")
            row["tracking_cost_mean"] = float(cost.mean())
            row["tracking_cost_median"] = float(cost.median())
        if "tube_checked_plans" in ok:
            plans = pd.to_numeric(ok["tube_checked_plans"], errors="coerce").fillna(0)
            row["tube_checked_plans"] = int(plans.sum())
            for col in ("tube_valid_rate", "tube_valid_plans"):
                row[col] = weighted_mean(ok[col], plans)   # pooled over the runs' checked plans
            ratio = pd.to_numeric(ok["tube_worst_ratio"], errors="coerce")
            row["tube_worst_ratio_max"] = float(ratio.max()) if ratio.notna().any() else float("nan")
        if "scenario_min_violation" in ok and len(ok):
            row["scenario_min_violation"] = float(pd.to_numeric(ok["scenario_min_violation"], errors="coerce").iloc[0])
            una = ok["unavoidable"].iloc[0]
            row["unavoidable"] = None if una is None or (isinstance(una, float) and np.isnan(una)) else bool(una)
        if "excess_violation" in ok:
            excess = pd.to_numeric(ok["excess_violation"], errors="coerce")
            row["excess_violation_max"], row["excess_violation_mean"] = float(excess.max()), float(excess.mean())
            regret = pd.to_numeric(ok["cost_regret"], errors="coerce")
            row["cost_regret_median"], row["cost_regret_mean"] = float(regret.median()), float(regret.mean())
        if "coverage" in ok:
            cov = pd.to_numeric(ok["coverage"], errors="coerce")
            row["coverage_mean"] = float(cov.mean()) if cov.notna().any() else float("nan")
            row["coverage_min"] = float(cov.min()) if cov.notna().any() else float("nan")
        for col in ("L_eps", "A_norm", "spectral_radius"):
            if col in ok:
                row[f"{col}_median"] = float(pd.to_numeric(ok[col], errors="coerce").median())
        if "terminal_feasible" in ok:
            tf = ok["terminal_feasible"].dropna()
            row["terminal_feasible_rate"] = float(tf.astype(bool).mean()) if len(tf) else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def warning_counts(episodes: pd.DataFrame) -> dict[str, int]:
    """The distinct messages of the ``warnings`` column (``"; "``-joined per episode) and how many episodes have each."""
    counts: dict[str, int] = {}
    if "warnings" in episodes:
        for cell in episodes["warnings"].dropna().astype(str):
            for msg in filter(None, cell.split("; ")):
                counts[msg] = counts.get(msg, 0) + 1
    return counts
