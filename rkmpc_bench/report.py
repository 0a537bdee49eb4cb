"""Reports: a results folder -> ``report.md`` + ``figures/*.png``; several folders -> one comparison CSV.

Library functions:

* :func:`write_report` reads the tables that :func:`rkmpc_bench.runner.run_experiment`
  wrote (``config.yaml``, ``steps.csv``, ``episodes.csv``, ``summary.csv``, and
  optionally ``plans.csv`` and ``versions.json``) and writes ``report.md`` and
  the figures into the same folder;
* :func:`compare` stacks the ``summary.csv`` of several folders into one table;
* :func:`add_cli` adds the ``report`` and ``compare`` subcommands to an
  ``argparse`` subparsers object.

Everything is headless (the Agg backend) and deterministic: the markdown is a
pure function of the folder's files (no timestamps, no absolute paths), the
figure names are fixed, figures are drawn at a fixed size and dpi.

Numbers in ``report.md`` are printed with :data:`SIG_DIGITS` significant digits
(``format(v, ".4g")``); rates are fractions in [0, 1]; ``n/a`` marks a missing
value (NaN). Times in the tables are in milliseconds.

The task (constraint bounds, targets, sampling time, state names and units,
declared uncertainty) comes from the folder's ``task.json``, else is rebuilt
from ``config.yaml``, else taken from the tables; the report says which
(details in :mod:`rkmpc_bench.report_data`).

The work is split by concern: :mod:`rkmpc_bench.report_data` reads the folder
(tables and task), :mod:`rkmpc_bench.report_tables` formats numbers and writes
the markdown tables, :mod:`rkmpc_bench.figures` draws the figures; this module
puts the report together and keeps the entry points above (their public
helpers are re-exported here).
"""
from __future__ import annotations

import contextlib
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from .figures import (DPI, FIGSIZE, MAX_LINES, TubeChoice, choose_tube, controller_colors, fig_path3d,  # noqa: F401
                      fig_phase, fig_solve_times, fig_states, fig_tube, fig_violation)
from .io import write_csv_atomic, write_text_atomic
from .metrics import warning_counts
from .outdir import FolderLock, check_output_file
from .report_data import SUMMARY_KEYS, Results, TaskInfo, box_bounds, load_results, read_table, task_info  # noqa: F401
from .report_tables import (MIN_COUNT, MIN_SOLVED, PAPER_TABLE_I, SAFETY_COLUMNS, SIG_DIGITS,  # noqa: F401
                            certificates_md, dominant_fallbacks, fmt, md_cell, safety_md, timing_md, timing_table)
from .tables_md import markdown_table

__all__ = ["write_report", "compare", "add_cli", "load_results", "Results", "SIG_DIGITS",
           "PAPER_TABLE_I", "fmt"]


def _slug(name: str) -> str:
    """A file-name-safe form of a scenario name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("_") or "scenario"


def _controllers(res: Results) -> list[str]:
    """Controller labels: config order first, then any others in table order."""
    labels = [c.get("label") or c.get("name") for c in res.config.get("controllers") or []]
    for df in (res.summary, res.steps):
        if "controller" in df:
            labels += [c for c in pd.unique(df["controller"].astype(str)) if c not in labels]
    return list(dict.fromkeys(str(x) for x in labels))


def _scenarios(res: Results) -> list[str]:
    names = [s.get("name") for s in res.config.get("scenarios") or []]
    for df in (res.summary, res.steps):
        if "scenario" in df:
            names += [s for s in pd.unique(df["scenario"].astype(str)) if s not in names]
    return list(dict.fromkeys(str(x) for x in names))


# ----------------------------------------------------------------------------
# the report
# ----------------------------------------------------------------------------
def _bounds_text(info: TaskInfo) -> str:
    return ", ".join(f"{fmt(info.lower.get(s, -np.inf))} <= {s} <= {fmt(info.upper.get(s, np.inf))}"
                     for s in info.constrained())


_TASK_SOURCE = {"task.json": "`task.json` in this folder",
                "config.yaml": "rebuilt from config.yaml (no usable task.json)",
                "tables": "not available (no usable task.json, env not instantiable)"}


def _task_lines(info: TaskInfo) -> list[str]:
    """Header lines on the task: where it came from, the state constraints (per scenario when they differ),
    units, declared uncertainty."""
    lines = [f"- task (bounds, targets, dt, names, units): {_TASK_SOURCE[info.source]}"]
    texts = {name: _bounds_text(info.for_scenario(name)) for name in info.boxes} or {"": _bounds_text(info)}
    if len(set(texts.values())) == 1:
        text = next(iter(texts.values()))
        if text:
            lines.append(f"- state constraints (box rows of the env's task): {text}")
    else:
        for name, text in texts.items():
            lines.append(f"- state constraints of scenario `{name}` (box rows): {text or 'none'}")
    if info.units:
        lines.append("- units (declared by the task): " + ", ".join(f"{k} [{v}]" for k, v in info.units.items()))
    for name, unc in info.uncertainty.items():
        lines.append(f"- declared uncertainty of scenario `{name}`: {json.dumps(unc, sort_keys=True)}")
    return lines


def _header(res: Results, info: TaskInfo) -> list[str]:
    cfg = res.config
    env_cfg = cfg.get("env") or {}
    seeds = list(cfg.get("seeds") or [])
    if not seeds and "seed" in res.episodes:
        seeds = sorted(pd.unique(res.episodes["seed"]))
    seeds_txt = ", ".join(str(s) for s in seeds[:10]) + (", ..." if len(seeds) > 10 else "")
    kw = env_cfg.get("kwargs") or {}
    lines = [f"# Report: {cfg.get('name', res.path.name)}", ""]
    run = cfg.get("run") if isinstance(cfg.get("run"), dict) else {}
    if run.get("partial"):
        lines += [f"> **Partial run**: interrupted by {run.get('interrupted_by', 'a signal')} after "
                  f"{run.get('episodes', '?')} of {run.get('episodes_planned', '?')} episodes; the tables hold the "
                  "finished episodes only, without certificates (`run` in config.yaml).", ""]
    lines.append(f"- experiment: `{cfg.get('name', '?')}`")
    lines.append(f"- env: `{info.env_id}`, kwargs {json.dumps(kw, sort_keys=True) if kw else '{} (env defaults)'}"
                 + (f", sampling time dt = {fmt(info.dt)} s" if info.dt else ""))
    lines.append(f"- seeds: {len(seeds)} ({seeds_txt})")
    for sc in cfg.get("scenarios") or []:
        t = info.targets.get(sc.get("name"))
        lines.append(f"- scenario `{sc.get('name')}`: initial state "
                     f"{sc.get('initial_state') if sc.get('initial_state') is not None else 'env default'}, "
                     f"target {[float(v) for v in t] if t is not None else 'env default'}")
    ctrls = [f"`{c.get('label')}` ({c.get('name')})" for c in cfg.get("controllers") or []]
    lines.append(f"- controllers: {', '.join(ctrls) if ctrls else 'n/a'}")
    lines.append(f"- episode steps: {cfg.get('episode_steps', 'n/a')}, reach_tol {cfg.get('reach_tol', 'n/a')}, "
                 f"violation_tol {cfg.get('violation_tol', 'n/a')}, plan steps {cfg.get('plan_steps', 'n/a')}")
    lines += _task_lines(info)
    lines.append("- config: `config.yaml` in this folder (the resolved config of the run)"
                 + (f"; configured output `{cfg['output']}`" if cfg.get("output") else ""))
    v = res.versions
    if v:
        pk = v.get("packages") or {}
        pk_txt = ", ".join(f"{k} {val}" for k, val in pk.items() if val)
        lines.append(f"- machine: {v.get('cpu', '?')} ({v.get('cpu_count', '?')} cores), "
                     f"Python {v.get('python', '?')}, {v.get('platform', '?')}")
        lines.append(f"- package versions (versions.json): {pk_txt}")
        src = v.get("source")
        if src:
            lines.append(f"- source: rkmpc-bench at git commit `{src.get('git_commit', '?')}`"
                         + (" with local changes" if src.get("dirty") else ""))
    else:
        lines.append("- package versions: not recorded (no versions.json)")
    lines += ["", f"Numbers are printed with {SIG_DIGITS} significant digits; rates are fractions in [0, 1]; "
                  "`n/a` marks a missing value; intervals are 95% Wilson score intervals over runs.", ""]
    return lines


def write_report(results_dir) -> Path:
    """Write ``results_dir/report.md`` and ``results_dir/figures/*.png``; return the report's path.

    Raises ``ValueError`` naming the folder and the missing file when the
    folder lacks one of ``config.yaml``, ``steps.csv``, ``episodes.csv``,
    ``summary.csv``.
    """
    res = load_results(results_dir)
    info = task_info(res)
    fig_dir = res.path / "figures"
    ctrls = _controllers(res)
    colors = controller_colors(ctrls)
    names = {str(c.get("label") or c.get("name")): str(c.get("name")) for c in res.config.get("controllers") or []}
    md = _header(res, info)
    for note in info.notes:
        md += [f"> Note: {note}", ""]

    def rel(p):
        return f"figures/{p.name}"

    # -- timing
    md += ["## Solve times (Table I)", ""]
    timing = timing_table(res, names)
    if timing.empty:
        md += ["No acted steps in steps.csv: no solve times.", ""]
    else:
        md += [timing_md(timing), "",
               "Per control step, over every acted step of every run and scenario (the final row of each "
               "episode, which has no action, is excluded). Latency is measured by the runner around "
               "`act` (measurement to input: problem data, solve, fallbacks); solver time is what the solver "
               "reports; the update is the learning from the last transition, timed around `observe` after the "
               "previous input was applied, and the cycle is update + latency, what must fit in the sampling "
               "time (`deadline_miss_rate` in episodes.csv and summary.csv). "
               "The paper's Table I reports min / mean / max compute time per MPC iteration in seconds on an "
               "Intel i7-10510 laptop with CVXPY + ECOS; it is shown here converted to ms, beside the "
               "controllers that implement the same method (`nominal-kmpc` -> Nominal MPC; `rkmpc-paper` and "
               "`rkmpc` -> RK-MPC).", ""]
        p = fig_solve_times(res, info, timing, fig_dir / "solve_times.png", colors, names)
        if p is not None:
            md += [f"![solve times]({rel(p)})", ""]

    # -- what each scenario allows
    if res.scenarios is not None and len(res.scenarios):
        md += ["## What each scenario allows (certificates under the true model)", "",
               certificates_md(res.scenarios), "",
               "From scenarios.csv (`rkmpc-bench certify`): the whole-episode optimal control problem under the "
               "env's true model, solved with IPOPT from several starts. v* is the least worst violation over the "
               "episode that any input sequence in the input set achieves: v* <= 0 means a safe path exists (with "
               "margin -v*); v* > 0 means the scenario is *unavoidable*: no controller can stay safe, and a "
               "controller's violation there is to be read against v* (`excess violation` = max(0, violation - "
               "max(v*, 0))). J* is the least tracking cost subject to a worst violation of at most max(v*, 0); "
               "`cost regret` = J / J* - 1. Privileged controllers (true model) are a yardstick, not ranked with "
               "the data-driven ones.", ""]

    # -- safety and tracking
    md += ["## Safety and tracking", ""]
    if res.summary.empty:
        md += ["summary.csv has no rows.", ""]
    else:
        md += [safety_md(res.summary, dominant_fallbacks(res.steps)), "",
               "From summary.csv, one row per env x controller x scenario over the runs that did not fail. "
               "Violation run rate: fraction of runs with a violating step (max_i (P x_t - q)_i > violation_tol "
               "for some t >= 1); max violation: largest max(0, max_i (P x_t - q)_i) over runs; min margin: "
               "smallest -max_t max_i (P x_t - q)_i (negative = violated); reached-target rate: fraction of runs "
               "with ||x_T - target|| < reach_tol; infeasible / fallback step rate: fraction of steps whose main "
               "problem was not solved / whose action came from a fallback (a controller whose own problem was solved at "
               "under 10% of its steps is labelled with the fallback that then acted). Tube validity (robust controllers, when "
               "the env has a true model): every checked plan's inputs are applied open loop to the true model "
               "from the true state, and each step k = 1..T is compared with the plan's back-offs row by row; "
               "`tube valid plans` is the share of plans inside at every k, `tube valid (plan, k)` the share of "
               "(plan, k) pairs inside, `worst deviation / back-off` the largest p_i'(x_k - xhat_k) / Gamma_ik "
               "(above 1: the tube failed); over fewer than 20 checked plans the count is shown instead.", ""]

    # -- figures per scenario
    md += ["## Figures", ""]
    if res.steps.empty or "scenario" not in res.steps:
        md += ["steps.csv has no rows: no trajectory figures.", ""]
    tube_missing = res.plans is None or res.plans.empty
    if tube_missing and not res.steps.empty:
        why = "plans.csv is missing" if res.plans is None else "plans.csv is empty"
        md += [f"Tube figures skipped: {why} (no controller reported a plan at the config's plan_steps).", ""]
    for sc in _scenarios(res) if not res.steps.empty and "scenario" in res.steps else []:
        slug = _slug(sc)
        sinfo = info.for_scenario(sc)   # its own box when scenarios override the env's
        md += [f"### Scenario `{sc}`", ""]
        p = fig_states(res, sinfo, sc, fig_dir / f"{slug}_states.png", colors)
        if p is not None:
            many = res.steps[res.steps["scenario"].astype(str) == sc].groupby("controller")["run_id"].nunique()
            how = ("median and 10-90% band over runs" if (many > MAX_LINES).any() else "one line per seed")
            md += [f"State trajectories ({how}); red: infeasible region beyond the box bounds; dashed: target.",
                   "", f"![{sc} states]({rel(p)})", ""]
        if sinfo.is_quadrotor:
            p = fig_path3d(res, sinfo, sc, fig_dir / f"{slug}_path3d.png", colors)
            if p is not None:
                md += ["3-D path inside the operating-region box.", "", f"![{sc} 3-D path]({rel(p)})", ""]
        p = fig_phase(res, sinfo, sc, fig_dir / f"{slug}_phase.png", colors)
        if p is not None:
            md += ["Phase plane with the safe box, the start and the target.", "", f"![{sc} phase]({rel(p)})", ""]
        p = fig_violation(res, sinfo, sc, fig_dir / f"{slug}_violation.png", colors)
        if p is not None:
            md += ["Violation magnitude over time (median and 10-90% band over runs).", "",
                   f"![{sc} violation]({rel(p)})", ""]
        if tube_missing:
            continue
        choice = choose_tube(res, sinfo, sc)
        if choice is None:
            md += [f"No plan recorded for scenario `{sc}` in plans.csv: tube figure skipped.", ""]
            continue
        p = fig_tube(res, sinfo, sc, choice, fig_dir / f"{slug}_tube.png", colors)
        if p is None:
            md += [f"No plotted state in the plan of scenario `{sc}`: tube figure skipped.", ""]
            continue
        kind = "a robust controller (nonzero back-offs)" if choice.robust else \
            "no controller with nonzero back-offs in this scenario, so the first recorded plan"
        against = ("the true model rolled forward open loop with the plan's inputs from the same true state "
                   "(the test of the tube)" if choice.open_loop else
                   "the realised closed loop of the same run (which re-plans after k = 1, so it tests the tube "
                   "at k = 1 only; these results predate the open-loop roll)")
        txt = (f"Tube: the plan of `{choice.run_id}` at step {choice.t_plan} ({kind}), horizon "
               f"{int(choice.plan['k'].max())}, against {against}.")
        if choice.negative_from is not None:
            txt += (f" Warning: negative back-offs (loosened constraints) from k = {choice.negative_from} "
                    f"(smallest {fmt(choice.negative_min)}).")
        if choice.empty_from:
            txt += " The tightened box is empty (lower + back-off > upper - back-off) for " + ", ".join(
                f"{s} from k = {k}" for s, k in choice.empty_from.items()) + "."
        if choice.inside is not None and choice.checked:
            txt += (f" The {'true' if choice.open_loop else 'realised'} state stayed inside the tube "
                    f"(plan ± back-off, every box row) at {choice.inside} of {choice.checked} planned steps k >= 1.")
        md += [txt, "", f"![{sc} tube]({rel(p)})", ""]

    # -- sweeps over the data budget
    grid = (res.config.get("sweep") or {}).get("grid") or {}
    if any(str(path).startswith("data.") for path in grid):
        from .report_sweep import write_budget_figures

        figs = write_budget_figures(res.path)
        md += ["## Safety against data budget", "",
               "Violating-run and reached-target rates against the number of training transitions N_D, pooled "
               "over the seeds and the scenarios of each group, with 95% Wilson bands (`data_budget.csv` holds "
               "the numbers). The dashed black line is the least achievable violating-run rate from the "
               "certificates (the share of the group's scenarios that no input sequence keeps safe).", ""]
        for gname, p in figs:
            md += [f"![data budget {gname}]({rel(p)})", ""]

    # -- recorded warnings
    counts = warning_counts(res.episodes)
    if counts:
        md += ["## Warnings", "", "Recorded in the `warnings` column of episodes.csv: the runs went ahead, "
               "and their numbers are to be read with these caveats.", "",
               markdown_table(["warning", "episodes"], [[md_cell(m), str(n)] for m, n in counts.items()]), ""]

    # -- failures
    if "error" in res.episodes:
        col = res.episodes["error"]
        err = res.episodes[col.notna() & (col.astype(str) != "")]
        if len(err):
            md += ["## Failed runs", "", markdown_table(["run", "error"], [[md_cell(r.run_id), md_cell(r.error)]
                                                                     for r in err.itertuples()]), ""]
    out = res.path / "report.md"
    write_text_atomic(out, "\n".join(md).rstrip() + "\n")
    return out


# ----------------------------------------------------------------------------
# comparison of several folders
# ----------------------------------------------------------------------------
def compare(dirs, output) -> pd.DataFrame:
    """Stack the ``summary.csv`` of several results folders into one table, written to ``output``.

    The first column ``results_dir`` is each folder as given; then ``env``,
    ``controller``, ``scenario`` and the summary figures (the union of every
    folder's columns; a column a folder lacks is empty for its rows). Rows are
    the union, in the order of ``dirs``. Raises ``ValueError`` naming a folder
    without ``summary.csv``.
    """
    dirs = [dirs] if isinstance(dirs, (str, Path)) else list(dirs)
    if not dirs:
        raise ValueError("compare: no results folders given")
    check_output_file(output)
    frames = []
    for d in dirs:
        path = Path(d) / "summary.csv"
        if not Path(d).is_dir():
            raise ValueError(f"compare: results folder {str(d)!r} does not exist or is not a folder")
        if not path.is_file():
            raise ValueError(f"compare: results folder {str(d)!r} has no summary.csv")
        df = read_table(path)
        df.insert(0, "results_dir", str(d))
        frames.append(df)
    table = pd.concat(frames, ignore_index=True, sort=False)
    lead = ["results_dir"] + [k for k in SUMMARY_KEYS if k in table.columns]
    table = table[lead + [c for c in table.columns if c not in lead]]
    write_csv_atomic(table, Path(output))
    return table


# ----------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------
def cmd_report(args) -> int:
    """``rkmpc-bench report RESULTS_DIR``."""
    import sys

    try:
        folder = Path(args.results_dir)
        with FolderLock(folder) if folder.is_dir() else contextlib.nullcontext():   # not while a run replaces it
            path = write_report(folder)
    except ValueError as exc:
        print(f"rkmpc-bench report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {path}")
    return 0


def cmd_compare(args) -> int:
    """``rkmpc-bench compare DIR1 DIR2 ... --output FILE.csv``."""
    import sys

    try:
        table = compare(args.dirs, args.output)
    except ValueError as exc:
        print(f"rkmpc-bench compare: {exc}", file=sys.stderr)
        return 2
    print(f"comparison of {len(args.dirs)} folder(s), {len(table)} row(s): {args.output}")
    return 0


def add_cli(subparsers) -> None:
    """Add the ``report`` and ``compare`` subcommands to an argparse subparsers object."""
    p = subparsers.add_parser("report", help="write report.md and figures/ of a results folder",
                              description="Write report.md and figures/ of a results folder. The task (bounds, "
                                          "targets, dt, units) is read from the folder's task.json, so the env need "
                                          "not be importable; a folder without one has it rebuilt from config.yaml "
                                          "(`rkmpc-bench task` adds the file).")
    p.add_argument("results_dir", metavar="RESULTS_DIR", help="a folder written by `rkmpc-bench run`")
    p.set_defaults(func=cmd_report)
    p = subparsers.add_parser("compare", help="join the summary.csv of several results folders into one CSV")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="results folders")
    p.add_argument("--output", "-o", required=True, metavar="FILE.csv", help="where to write the comparison table")
    p.set_defaults(func=cmd_compare)
