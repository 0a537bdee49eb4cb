"""The markdown tables of ``report.md`` and the number format they share.

Numbers in ``report.md`` are printed with :data:`SIG_DIGITS` significant digits
(``format(v, ".4g")``); rates are fractions in [0, 1]; ``n/a`` marks a missing
value (NaN). Times in the tables are in milliseconds.

:func:`timing_table` and :func:`timing_md` give the solve times beside the
paper's Table I (:data:`PAPER_TABLE_I`); :func:`certificates_md` the scenario
certificates (``scenarios.csv``); :func:`safety_md` the safety-and-tracking
table of ``summary.csv`` (:data:`SAFETY_COLUMNS`). :func:`fmt` formats one
number, :func:`md_cell` escapes one cell.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .report_data import SUMMARY_KEYS, Results
from .tables_md import markdown_table

__all__ = ["SIG_DIGITS", "PAPER_TABLE_I", "fmt", "md_cell", "acted_steps", "paper_reference", "timing_table",
           "timing_md", "SAFETY_COLUMNS", "certificates_md", "MIN_COUNT", "MIN_SOLVED", "dominant_fallbacks",
           "safety_md"]

#: Significant digits of every number printed in ``report.md``.
SIG_DIGITS = 4

#: Table I of the paper: min / mean / max compute time of an MPC iteration in
#: seconds (Intel i7-10510 laptop, CVXPY + ECOS), by env id and controller kind.
PAPER_TABLE_I = {
    ("rkmpc_bench/Duffing-v0", "nominal"): (0.005, 0.012, 0.061),
    ("rkmpc_bench/Duffing-v0", "rkmpc"): (0.012, 0.016, 0.324),
    ("rkmpc_bench/Quadrotor-v0", "nominal"): (0.027, 0.036, 0.217),
    ("rkmpc_bench/Quadrotor-v0", "rkmpc"): (0.062, 0.079, 1.184),
}
_PAPER_EXPERIMENT = {"rkmpc_bench/Duffing-v0": "Duffing oscillator",
                     "rkmpc_bench/Quadrotor-v0": "Quadrotor waypoint"}
#: Controller registry name -> (kind in PAPER_TABLE_I, how the paper column is labelled).
_PAPER_KIND = {
    "nominal-kmpc": ("nominal", "Nominal MPC"),
    "rkmpc-paper": ("rkmpc", "RK-MPC (Ours)"),
    "rkmpc": ("rkmpc", "RK-MPC (Ours), shown beside this suite's `rkmpc` (not the paper's implementation)"),
}


# ----------------------------------------------------------------------------
# formatting
# ----------------------------------------------------------------------------
def fmt(value) -> str:
    """A number as printed in ``report.md``: ``SIG_DIGITS`` significant digits, ``n/a`` for NaN."""
    if value is None:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    try:
        v = float(value)
    except (TypeError, ValueError):
        return md_cell(str(value))
    if not math.isfinite(v):
        return "n/a" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if float(v).is_integer() and abs(v) < 10 ** SIG_DIGITS:
        return str(int(v))
    return format(v, f".{SIG_DIGITS}g")


def _fmt_int(value) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return "n/a" if not math.isfinite(v) else str(int(round(v)))


def _fmt_rate_ci(rate, lo, hi) -> str:
    return f"{fmt(rate)} [{fmt(lo)}, {fmt(hi)}]"


def _fmt_triple(a, b, c) -> str:
    return f"{fmt(a)} / {fmt(b)} / {fmt(c)}"


def _fmt_pair(a, b) -> str:
    """``a / b``, or a dash when neither is known (a folder written before the column existed)."""
    return "—" if not (np.isfinite(a) or np.isfinite(b)) else f"{fmt(a)} / {fmt(b)}"


def md_cell(text: str) -> str:
    """Escape a string for a markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


# ----------------------------------------------------------------------------
# tables
# ----------------------------------------------------------------------------
def acted_steps(steps: pd.DataFrame) -> pd.DataFrame:
    """Rows of steps.csv with an action (the final row of each episode has an empty wall time)."""
    if steps.empty or "wall_time_s" not in steps:
        return steps.iloc[0:0]
    return steps[pd.to_numeric(steps["wall_time_s"], errors="coerce").notna()]


def paper_reference(env_id: str, controller_name: str):
    kind = _PAPER_KIND.get(controller_name)
    if kind is None or (env_id, kind[0]) not in PAPER_TABLE_I:
        return None
    return PAPER_TABLE_I[(env_id, kind[0])], f"Table I, {_PAPER_EXPERIMENT[env_id]}, {kind[1]}"


def timing_table(res: Results, names: dict) -> pd.DataFrame:
    """min / mean / max of per-step latency and solver time, mean / max of update and cycle, in ms (steps.csv).

    Latency is ``wall_time_s`` (around ``act``), the update ``update_time_s``
    (around ``observe``, the learning from the last transition), the cycle
    their sum per step. Folders without ``update_time_s`` give NaN there.
    """
    acted = acted_steps(res.steps)
    rows = []
    if acted.empty:
        return pd.DataFrame(rows)
    for (env, ctrl), g in acted.groupby(["env", "controller"], sort=False):
        wall = 1e3 * g["wall_time_s"].to_numpy(float)
        solv = 1e3 * pd.to_numeric(g["solver_time_s"], errors="coerce").to_numpy(float)
        solv = solv[np.isfinite(solv)]
        upd = (1e3 * pd.to_numeric(g["update_time_s"], errors="coerce").to_numpy(float)
               if "update_time_s" in g else np.full(len(g), np.nan))
        cycle = wall + np.nan_to_num(upd, nan=0.0)
        has_upd = bool(np.isfinite(upd).any())
        ref = paper_reference(str(env), names.get(str(ctrl), str(ctrl)))
        rows.append({
            "env": env, "controller": ctrl, "steps": len(g),
            "wall_min_ms": wall.min(), "wall_mean_ms": wall.mean(), "wall_max_ms": wall.max(),
            "solver_min_ms": solv.min() if solv.size else np.nan,
            "solver_mean_ms": solv.mean() if solv.size else np.nan,
            "solver_max_ms": solv.max() if solv.size else np.nan,
            "update_mean_ms": float(np.nanmean(upd)) if has_upd else np.nan,
            "update_max_ms": float(np.nanmax(upd)) if has_upd else np.nan,
            "cycle_mean_ms": cycle.mean() if has_upd else np.nan,
            "cycle_max_ms": cycle.max() if has_upd else np.nan,
            "paper_min_ms": 1e3 * ref[0][0] if ref else np.nan,
            "paper_mean_ms": 1e3 * ref[0][1] if ref else np.nan,
            "paper_max_ms": 1e3 * ref[0][2] if ref else np.nan,
            "paper_ref": ref[1] if ref else "",
        })
    return pd.DataFrame(rows)


def timing_md(tab: pd.DataFrame) -> str:
    header = ["env", "controller", "steps", "latency ms (min / mean / max)",
              "solver time ms (min / mean / max)", "update ms (mean / max)", "cycle ms (mean / max)",
              "paper ms (min / mean / max)", "paper row"]
    rows = []
    for _, r in tab.iterrows():
        paper = _fmt_triple(r.paper_min_ms, r.paper_mean_ms, r.paper_max_ms) if r.paper_ref else "—"
        rows.append([md_cell(r.env), md_cell(r.controller), _fmt_int(r.steps),
                     _fmt_triple(r.wall_min_ms, r.wall_mean_ms, r.wall_max_ms),
                     _fmt_triple(r.solver_min_ms, r.solver_mean_ms, r.solver_max_ms),
                     _fmt_pair(r.update_mean_ms, r.update_max_ms), _fmt_pair(r.cycle_mean_ms, r.cycle_max_ms),
                     paper, md_cell(r.paper_ref) if r.paper_ref else "—"])
    return markdown_table(header, rows)


#: Columns of the safety-and-tracking table: (header, summary.csv column(s), kind).
SAFETY_COLUMNS = (
    ("runs", "runs", "int"),
    ("failed", "failed_runs", "int"),
    ("violation run rate [95% CI]", ("violation_run_rate", "violation_run_rate_lo", "violation_run_rate_hi"), "ci"),
    ("max violation", "max_violation_max", "num"),
    ("min margin", "min_margin_min", "num"),
    ("reached-target rate [95% CI]", ("reached_target_rate", "reached_target_rate_lo", "reached_target_rate_hi"), "ci"),
    ("RMS error (mean)", "rms_error_mean", "num"),
    ("final error (median)", "final_error_median", "num"),
    ("infeasible step rate", "infeasible_step_rate", "num"),
    ("fallback step rate", "fallback_step_rate", "num"),
    ("coverage (mean)", "coverage_mean", "num"),
    ("certified step rate", "certified_rate", "num"),
    ("violating steps: certified / uncertified", ("violations_certified", "violations_uncertified"), "pair"),
    ("tube valid plans", "tube_valid_plans", "num"),
    ("tube valid (plan, k)", "tube_valid_rate", "num"),
    ("worst deviation / back-off", "tube_worst_ratio_max", "num"),
    ("tracking cost J (median)", "tracking_cost_median", "num"),
    ("excess violation (max)", "excess_violation_max", "num"),
    ("cost regret (median)", "cost_regret_median", "num"),
)


def _truthy(value) -> bool:
    """A boolean cell of a table read back from CSV (True, "True", 1; NaN and empty are False)."""
    if isinstance(value, str):
        return value.strip().lower() in ("true", "1", "yes")
    try:
        return bool(value) and not (isinstance(value, float) and np.isnan(value))
    except (TypeError, ValueError):
        return False


def certificates_md(scen: pd.DataFrame) -> str:
    header = ["scenario", "v* (least worst violation)", "safe path exists", "margin", "oracle cost J*",
              "oracle final error", "status", "solve time s"]
    rows = []
    for _, r in scen.iterrows():
        v = r.get("min_violation", np.nan)
        safe = "n/a" if pd.isna(v) else ("yes" if float(v) <= 0 else "no: unavoidable")
        rows.append([md_cell(r.get("scenario", "")), fmt(v), safe, fmt(-float(v)) if pd.notna(v) else "n/a",
                     fmt(r.get("oracle_cost", np.nan)), fmt(r.get("oracle_final_error", np.nan)),
                     md_cell(f"{r.get('status_violation', '')} / {r.get('status_cost', '')}"),
                     fmt(r.get("solve_time_s", np.nan))])
    return markdown_table(header, rows)


#: Rates over fewer plans than this are shown as their count, not as a rate.
MIN_COUNT = 20
#: A controller whose own problem was solved at less than this share of its steps is labelled by its fallback.
MIN_SOLVED = 0.1
_TUBE_RATE_KEYS = ("tube_valid_plans", "tube_valid_rate", "tube_worst_ratio_max")


def dominant_fallbacks(steps: pd.DataFrame) -> dict:
    """``(controller, scenario) -> the fallback kind that acted most often`` (over steps with a fallback)."""
    acted = acted_steps(steps)
    if acted.empty or "fallback_kind" not in acted:
        return {}
    fb = acted[acted["fallback_kind"].astype(object).fillna("").astype(str) != ""]   # an all-NaN column is float
    if fb.empty:
        return {}
    return {key: str(g["fallback_kind"].astype(str).value_counts().index[0])
            for key, g in fb.groupby(["controller", "scenario"], sort=False)}


def safety_md(summary: pd.DataFrame, fallbacks: dict | None = None) -> str:
    cols = [c for c in SAFETY_COLUMNS
            if all(k in summary.columns for k in ((c[1],) if isinstance(c[1], str) else c[1]))]
    header = ["env", "controller", "scenario"] + [c[0] for c in cols]
    rows = []
    for _, r in summary.iterrows():
        cells = [md_cell(r.get(k, "")) for k in SUMMARY_KEYS]
        if _truthy(r.get("privileged")):
            cells[1] += " (privileged: true model, not ranked)"
        solved = 1.0 - float(r.get("infeasible_step_rate", 0.0) or 0.0)
        if solved < MIN_SOLVED:
            kind = (fallbacks or {}).get((r.get("controller"), r.get("scenario")), "its fallback")
            cells[1] += f" (own problem solved at {100 * solved:.1f}% of steps: this is the behaviour of `{kind}`)"
        if _truthy(r.get("unavoidable")):
            cells[2] += " (unavoidable)"
        plans = r.get("tube_checked_plans", np.nan)
        few = pd.notna(plans) and 0 < float(plans) < MIN_COUNT
        for _, key, kind in cols:
            if few and key in _TUBE_RATE_KEYS:
                cells.append(f"n/a ({int(plans)} plans)")
            elif kind == "int":
                cells.append(_fmt_int(r[key]))
            elif kind == "ci":
                cells.append(_fmt_rate_ci(*(r[k] for k in key)))
            elif kind == "pair":
                cells.append(" / ".join(_fmt_int(r[k]) for k in key))
            else:
                cells.append(fmt(r[key]))
        rows.append(cells)
    return markdown_table(header, rows)
