"""Markdown tables of a results folder, as the README shows them (and a test checks them against).

Every results table of the README is generated from a committed results
folder by one of these functions and preceded by a marker naming the call::

    <!-- table: detail results/paper/duffing_paper -->

``tests/test_readme_results.py`` regenerates each marked table from the
committed CSVs and compares it with the README, so a README figure cannot
drift from the folder it names. Run ``python -m rkmpc_bench.tables_md KIND
FOLDER [ARGS]`` to print one, ``python -m rkmpc_bench.tables_md --update
README.md`` to rewrite every marked table after a rerun.

Kinds
-----
``detail FOLDER``
    One row per scenario and controller (``summary.csv``, ``scenarios.csv``); latency is the
    mean time around ``act``, cycle the mean of latency + update (``observe``) per step.
``matrix FOLDER``
    Scenarios as rows, controllers as columns: violating runs (largest
    violation), reach rate; scenarios sharing a prefix ending in digits
    (``random000``...) pooled into one row.
``robust FOLDER CONTROLLER...``
    Per scenario (pooled as in ``matrix``), for each named controller:
    certified steps / tube valid plans / one-step coverage / excess violation.
``budget FOLDER``
    The data-budget sweep's pooled table (``data_budget.csv``): violating /
    reached runs per group, controller and budget.
``bench FILE.csv``
    The solve-time benchmark's per-controller figures (``rkmpc-bench bench``).
``certificates FOLDER...``
    The scenario certificates of the folders named (``scenarios.csv``): per
    env and scenario family, the least achievable worst violation ``v*``,
    whether a safe path exists, and the oracle cost ``J*`` (a family's range).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from .metrics import weighted_mean

__all__ = ["detail", "matrix", "robust", "budget", "bench", "certificates", "table", "markdown_table", "marked_tables", "update_markdown", "KINDS"]


def _g(value, digits: int = 3) -> str:
    """A number with ``digits`` significant digits, ``-`` when missing."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    v = float(value)
    if v == 0:
        return "0"
    if abs(v) >= 10 ** digits:
        return f"{v:.0f}"     # 221, not 2.2e+02
    return f"{v:.{digits}g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table of string cells (the README's and the reports' tables)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _read(folder: Path, name: str) -> pd.DataFrame:
    path = Path(folder) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such table")
    return pd.read_csv(path)


def _label(row) -> str:
    return f"{row['controller']} (privileged)" if bool(row.get("privileged", False)) else str(row["controller"])


def _vstar(row) -> str:
    v = row.get("scenario_min_violation", np.nan)
    if not np.isfinite(v):
        return str(row["scenario"])
    tag = ", unavoidable" if bool(row.get("unavoidable", False)) else ""
    return f"{row['scenario']} ({_g(v)}{tag})"


def _has_tube(row) -> bool:
    return bool(row.get("tube_checked_plans", 0) > 0 or np.isfinite(row.get("coverage_mean", np.nan)))


def _tube_plans(row) -> str:
    n = int(row.get("tube_checked_plans", 0) or 0)
    if n == 0:
        return "-"
    return f"({n} plans)" if n < 20 else _g(row["tube_valid_plans"])


def detail(folder) -> str:
    """One row per scenario and controller (see the module docstring)."""
    s = _read(folder, "summary.csv")
    header = ["scenario (v*)", "controller", "violating runs", "max violation", "excess violation", "reached",
              "final error (median)", "certified steps", "tube valid plans", "tube valid (plan, k)",
              "one-step coverage", "cost regret (median)", "latency ms (mean)", "cycle ms (mean)"]
    rows, last = [], None
    for _, r in s.iterrows():
        tube = _has_tube(r)
        rows.append([
            _vstar(r) if r["scenario"] != last else "", _label(r),
            f"{int(r['violating_runs'])}/{int(r['runs'])}", _g(r["max_violation_max"]),
            _g(r.get("excess_violation_max", np.nan)), f"{int(r['reached_runs'])}/{int(r['runs'])}",
            _g(r["final_error_median"]), _g(r["certified_rate"], 2) if tube else "-",
            _tube_plans(r), _g(r["tube_valid_rate"]) if tube and r["tube_checked_plans"] >= 20 else "-",
            _g(r["coverage_mean"]) if tube else "-", _g(r.get("cost_regret_median", np.nan)),
            _g(1e3 * r["wall_time_mean_s"], 2), _g(1e3 * r.get("cycle_time_mean_s", np.nan), 2)])
        last = r["scenario"]
    return markdown_table(header, rows)


def _group(name: str) -> str:
    """``random003`` -> ``random``: seeded scenario families pool into one row."""
    m = re.fullmatch(r"(.*?)(\d{3,})", str(name))
    return m.group(1) if m else str(name)


def _pooled(folder) -> tuple[pd.DataFrame, dict]:
    """Episodes grouped by scenario family and controller, and each family's member count."""
    ep = _read(folder, "episodes.csv")
    ep = ep.assign(family=ep["scenario"].map(_group))
    sizes = ep.groupby("family")["scenario"].nunique().to_dict()
    return ep, sizes


def _family_label(family: str, n: int, scen: pd.DataFrame | None) -> str:
    name = family if n == 1 else f"{n} {family} pairs"
    if scen is None:
        return name
    members = scen[scen["scenario"].map(_group) == family]
    if members.empty:
        return name
    v = members["min_violation"].to_numpy(float)
    if n == 1:
        tag = ", unavoidable" if v[0] > 0 else ""
        return f"{name} ({_g(v[0])}{tag})"
    return f"{name} ({_g(v.min())} to {_g(v.max())})"


def _scenarios_csv(folder) -> pd.DataFrame | None:
    path = Path(folder) / "scenarios.csv"
    return pd.read_csv(path) if path.is_file() else None


def _violating(ep: pd.DataFrame) -> pd.Series:
    """Violating runs as :func:`rkmpc_bench.metrics.summarize` counts them (a step outside the safe set)."""
    return ep["violating_steps"].fillna(0) > 0


def matrix(folder) -> str:
    """Scenario families as rows, controllers as columns (see the module docstring)."""
    ep, sizes = _pooled(folder)
    scen = _scenarios_csv(folder)
    ctrl = list(dict.fromkeys(ep["controller"]))
    priv = ep.groupby("controller")["privileged"].any().to_dict() if "privileged" in ep else {}
    header = ["scenario (v*)"] + [f"{c} (privileged)" if priv.get(c, False) else c for c in ctrl]
    rows = []
    for fam in dict.fromkeys(ep["family"]):
        row = [_family_label(fam, sizes[fam], scen)]
        for c in ctrl:
            g = ep[(ep["family"] == fam) & (ep["controller"] == c)]
            viol = _violating(g)
            cell = f"{int(viol.sum())}/{len(g)}"
            if viol.any():
                cell += f" (max {_g(g['max_violation'].max(), 2)})"
            reach = g["reached_target"].fillna(False).astype(bool).mean() if len(g) else np.nan
            rows_reach = f"{100 * reach:.0f}%" if np.isfinite(reach) else "-"
            row.append(f"{cell}, {rows_reach}")
        rows.append(row)
    return markdown_table(header, rows)


def robust(folder, *controllers: str) -> str:
    """Certified / tube valid plans / one-step coverage / excess violation per family (module docstring)."""
    ep, sizes = _pooled(folder)
    header = ["scenario"] + [f"{c}: certified / tube valid plans / one-step coverage / excess violation"
                             for c in controllers]
    rows = []
    for fam in dict.fromkeys(ep["family"]):
        row = [fam if sizes[fam] == 1 else f"{fam} pairs"]
        for c in controllers:
            g = ep[(ep["family"] == fam) & (ep["controller"] == c)]
            if g.empty:
                raise KeyError(f"controller {c!r} has no episodes in {folder}")
            cert = weighted_mean(g["certified_rate"], g["steps"])          # pooled as summary.csv pools
            valid = weighted_mean(g["tube_valid_plans"], g["tube_checked_plans"])
            cov = g["coverage"].mean() if "coverage" in g else np.nan                # as summary.csv's coverage_mean
            exc = g["excess_violation"].max() if "excess_violation" in g else np.nan
            row.append(" / ".join([_g(cert, 2), _g(valid), _g(cov), _g(exc, 2)]))
        rows.append(row)
    return markdown_table(header, rows)


def budget(folder) -> str:
    """The data-budget sweep's pooled table: violating / reached runs per group, controller and budget."""
    d = _read(folder, "data_budget.csv")
    budgets = sorted(d["N_D"].unique())
    header = ["group (runs per point)", "controller"] + [f"N_D = {b}" if i == 0 else str(b)
                                                         for i, b in enumerate(budgets)]
    rows = []
    for grp in dict.fromkeys(d["group"]):
        gd = d[d["group"] == grp]
        first = True
        for c in dict.fromkeys(gd["controller"]):
            cd = gd[gd["controller"] == c].set_index("N_D")
            runs = int(cd["runs"].iloc[0])
            cells = [f"{int(cd.loc[b, 'violating_runs'])} / {int(cd.loc[b, 'reached_runs'])}" if b in cd.index
                     else "-" for b in budgets]
            rows.append([f"{grp} ({runs})" if first else "", c] + cells)
            first = False
    return markdown_table(header, rows)


#: The paper's Table I (ms, min / mean / max; mean / max for the quadrotor) beside the bench's rows.
PAPER_TABLE_I = {("Duffing", "nominal-kmpc"): "5 / 12 / 61", ("Duffing", "rkmpc-paper"): "12 / 16 / 324",
                 ("Quadrotor", "rkmpc"): "79 / 1180 (RK-MPC)"}


def bench(csv_path) -> str:
    """The solve-time benchmark's table (``rkmpc-bench bench ... -o FILE.csv``): ms per step after the first.

    Latency (median, mean, p95, max) is the time from measurement to input
    (``act``); update is the learning from the last transition done in
    ``observe`` after the input is applied, and cycle their sum. A CSV from
    before the two were timed apart has no update column (shown ``-``).
    """
    d = pd.read_csv(csv_path) if Path(csv_path).is_file() else _read(Path(csv_path).parent, Path(csv_path).name)
    header = ["controller", "solver", "latency median", "latency mean", "p95", "max", "solver mean", "own work",
              "latency/solver", "update mean", "cycle mean", "rebuild-each-step", "speedup", "paper Table I"]
    rows = []
    for _, r in d.iterrows():
        env = "Quadrotor" if "quadrotor" in str(r["env"]).lower() else "Duffing"
        solver_ms = r["solver_mean_ms"]
        has_solver = np.isfinite(solver_ms) and solver_ms > 0
        rows.append([str(r["controller"]), str(r["solver"]), _g(r["wall_median_ms"]), _g(r["wall_mean_ms"]),
                     _g(r["wall_p95_ms"]), _g(r["wall_max_ms"]), _g(solver_ms) if has_solver else "-",
                     _g(r["own_mean_ms"]) if has_solver else "-",
                     f"{r['overhead']:.2f}" if has_solver else "-",
                     _g(r["update_mean_ms"]) if "update_mean_ms" in r else "-",
                     _g(r["cycle_mean_ms"]) if "cycle_mean_ms" in r else "-",
                     _g(r["baseline_mean_ms"]) if has_solver else "-",
                     f"{r['speedup']:.1f}x" if has_solver else "-",
                     PAPER_TABLE_I.get((env, str(r["controller"])), "-")])
    return markdown_table(header, rows)


def _span(values) -> str:
    """One value, or ``min to max`` of a scenario family's values."""
    v = np.asarray(values, dtype=float)
    lo, hi = _g(v.min()), _g(v.max())
    return lo if lo == hi else f"{lo} to {hi}"


def certificates(folder, *more) -> str:
    """The certificates of every scenario of the folders named (see the module docstring)."""
    header = ["env", "scenario", "v*", "safe path", "oracle cost J*"]
    rows = []
    for f in (folder,) + more:
        scen = _read(f, "scenarios.csv")
        scen = scen.assign(family=scen["scenario"].map(_group))
        for (env, fam), g in scen.groupby(["env", "family"], sort=False):
            n = len(g)
            safe = g["safe_feasible"].astype(bool)
            if safe.all():
                path = "yes"
            elif g["unavoidable"].astype(bool).all():
                path = "**no: unavoidable**"
            else:
                path = f"{int(safe.sum())} of {n}"
            rows.append([str(env).split("/")[-1].rsplit("-v", 1)[0], fam if n == 1 else f"{n} {fam} pairs",
                         _span(g["min_violation"]), path, _span(g["oracle_cost"])])
    return markdown_table(header, rows)


KINDS = {"detail": detail, "matrix": matrix, "robust": robust, "budget": budget, "bench": bench,
         "certificates": certificates}

#: A README line that marks the table after it as generated: ``<!-- table: KIND FOLDER [ARGS] -->``.
MARKER = re.compile(r"^<!-- table: (.+?) -->$")


def marked_tables(text: str) -> list[tuple[str, int, int]]:
    """``(spec, first, end)`` line ranges of every marked table of a markdown text (blank lines skipped)."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = MARKER.match(line.strip())
        if not m:
            continue
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        k = j
        while k < len(lines) and lines[k].startswith("|"):
            k += 1
        out.append((m.group(1), j, k))
    return out


def update_markdown(path, root=None) -> int:
    """Rewrite every marked table of the markdown file ``path`` from its folder; return how many changed."""
    path = Path(path)
    root = Path(root) if root is not None else path.parent
    lines = path.read_text(encoding="utf-8").splitlines()
    changed = 0
    for spec, first, end in reversed(marked_tables("\n".join(lines))):
        new = table(spec, root).splitlines()
        if lines[first:end] != new:
            lines[first:end] = new
            changed += 1
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return changed


def table(spec: str, root: str | Path = ".") -> str:
    """The table of a README marker's spec, e.g. ``"detail results/paper/duffing_paper"`` (paths from ``root``)."""
    kind, folder, *args = spec.split()   # (for ``bench`` the "folder" is the CSV file)
    if kind not in KINDS:
        raise ValueError(f"table kind: expected one of {list(KINDS)}, got {kind!r}")
    if kind == "certificates":          # every argument is a folder, all of them from ``root``
        args = [Path(root) / a for a in args]
    return KINDS[kind](Path(root) / folder, *args)


if __name__ == "__main__":  # python -m rkmpc_bench.tables_md KIND FOLDER [ARGS] | --update README.md
    if len(sys.argv) == 3 and sys.argv[1] == "--update":
        print(f"{update_markdown(sys.argv[2])} table(s) rewritten in {sys.argv[2]}")
        sys.exit(0)
    if len(sys.argv) < 3:
        print(__doc__)
        sys.exit(2)
    print(table(" ".join(sys.argv[1:])))
