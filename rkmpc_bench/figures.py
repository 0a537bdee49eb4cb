"""The figures of ``report.md``: states, phase plane, 3-D path, solve times, violations, tubes.

Every figure is drawn headless (the Agg backend) at a fixed size and dpi
(:data:`FIGSIZE`, :data:`DPI`) and saved without a timestamp, so a figure is
a pure function of the folder's files. Each ``fig_*`` function returns the
path it wrote, or ``None`` when it had nothing to draw.
"""
from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from .io import write_bytes_atomic  # noqa: E402
from .report_data import TaskInfo  # noqa: E402
from .report_tables import acted_steps, fmt, paper_reference  # noqa: E402

__all__ = ["FIGSIZE", "DPI", "MAX_LINES", "controller_colors", "fig_states", "fig_phase", "fig_path3d",
           "fig_solve_times", "fig_violation", "TubeChoice", "choose_tube", "fig_tube"]

#: Figure size (inches) and resolution of every figure.
FIGSIZE = (8.0, 5.0)
DPI = 120
_BAND = (10, 90)          # percentiles of the band drawn when there are many runs
MAX_LINES = 3            # up to this many runs per controller: one line per run
_MAX_PANELS = 6           # state subplots per figure


# ----------------------------------------------------------------------------
# units
# ----------------------------------------------------------------------------
_ANGLE_NAMES = ("roll", "pitch", "yaw", "phi", "theta", "psi")
_POSITION_SETS = (("x", "y", "z"), ("x_p", "y_p", "z_p"), ("px", "py", "pz"), ("pos_x", "pos_y", "pos_z"))


def _unit(info: TaskInfo, name: str) -> str:
    """Axis label of state ``name``: its declared unit; from a task.json without units the bare name; only for a
    task rebuilt without task.json, the unit guessed from the env id (as before task.json existed)."""
    if info.units:
        unit = info.units.get(name)
        return f"{name} [{unit}]" if unit else name
    if info.source == "task.json":
        return name
    n = name.lower()
    if "duffing" in info.env_id.lower():
        return {"x_p": "x_p (position) [-]", "y_p": "y_p (velocity) [1/s]"}.get(name, f"{name} [-]")
    if info.is_quadrotor:
        if n in ("x", "y", "z", "x_p", "y_p", "z_p", "px", "py", "pz", "pos_x", "pos_y", "pos_z"):
            return f"{name} [m]"
        if n in _ANGLE_NAMES:
            return f"{name} [rad]"
        if n.startswith("v"):
            return f"{name} [m/s]"
        if n.startswith("w") or n.startswith("omega") or n in ("p", "q", "r"):
            return f"{name} [rad/s]"
    return f"{name} [state units]"


def _quad_positions(names: list[str]) -> list[str]:
    for triple in _POSITION_SETS:
        if all(s in names for s in triple):
            return list(triple)
    return list(names[:3])


def _plot_states_for(info: TaskInfo, names: list[str]) -> list[str]:
    """Which states get a subplot: all when few; for the quadrotor positions (+ angles)."""
    if info.is_quadrotor:
        pos = _quad_positions(names)
        angles = [s for s in names if s.lower() in _ANGLE_NAMES][:3]
        return pos + angles
    if len(names) <= _MAX_PANELS:
        return list(names)
    constrained = [s for s in info.constrained() if s in names]
    return (constrained or names)[:_MAX_PANELS]


# ----------------------------------------------------------------------------
# figure helpers
# ----------------------------------------------------------------------------
def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", metadata={"Software": None})
    finally:
        plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())
    return path


def controller_colors(controllers: list[str]) -> dict:
    cmap = plt.get_cmap("tab10")
    return {c: cmap(i % 10) for i, c in enumerate(controllers)}


def _runs(df: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    return [(rid, g.sort_values("t")) for rid, g in df.groupby("run_id", sort=False)]


def _band(df: pd.DataFrame, col: str):
    """Per-time median and the 10-90 % band of ``col`` over the runs in ``df``."""
    wide = df.pivot_table(index="t", columns="run_id", values=col, aggfunc="first", dropna=False).sort_index()
    vals = wide.to_numpy(float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(vals, axis=1)
        lo = np.nanpercentile(vals, _BAND[0], axis=1)
        hi = np.nanpercentile(vals, _BAND[1], axis=1)
    return wide.index.to_numpy(float), med, lo, hi


def _draw_runs(ax, info, df, col, color, label):
    """One line per run (few runs) or the median and 10-90 % band (many runs)."""
    runs = _runs(df)
    if len(runs) > MAX_LINES:
        t, med, lo, hi = _band(df, col)
        ax.fill_between(info.times(t), lo, hi, color=color, alpha=0.25, linewidth=0)
        ax.plot(info.times(t), med, color=color, lw=1.8,
                label=f"{label} (median, {_BAND[0]}-{_BAND[1]}% band, {len(runs)} runs)")
        return
    styles = ("-", "--", ":")
    for i, (_, g) in enumerate(runs):
        ax.plot(info.times(g["t"]), g[col].to_numpy(float), color=color, lw=1.4, ls=styles[i % 3],
                label=f"{label} (seed {g['seed'].iloc[0]})" if "seed" in g else label)


def _shade_bounds(ax, lo, hi, label_done: list, pad_frac: float = 0.05):
    """Bound lines and the infeasible region beyond them (after the data set the limits)."""
    ymin, ymax = ax.get_ylim()
    for b in (lo, hi):
        if b is not None:
            ymin, ymax = min(ymin, b), max(ymax, b)
    pad = pad_frac * (ymax - ymin if ymax > ymin else 1.0)
    ymin, ymax = ymin - pad, ymax + pad
    lab = None if label_done else "infeasible region"
    if hi is not None:
        ax.axhspan(hi, ymax, color="tab:red", alpha=0.12, lw=0, label=lab)
        ax.axhline(hi, color="tab:red", lw=1.0)
        lab = None
    if lo is not None:
        ax.axhspan(ymin, lo, color="tab:red", alpha=0.12, lw=0, label=lab)
        ax.axhline(lo, color="tab:red", lw=1.0)
    if (lo is not None or hi is not None) and not label_done:
        label_done.append(True)
    ax.set_ylim(ymin, ymax)


def _grid(n: int, quad: bool):
    if quad and n > 3:
        return 3, 2
    if n <= 3:
        return n, 1
    return int(math.ceil(n / 2)), 2


# ----------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------
def fig_states(res, info, scenario, out: Path, colors) -> Path | None:
    """State trajectories of every controller over time, one subplot per state."""
    sub = res.steps[res.steps["scenario"].astype(str) == scenario]
    states = [s for s in _plot_states_for(info, info.state_names) if s in sub.columns]
    if sub.empty or not states:
        return None
    nrows, ncols = _grid(len(states), info.is_quadrotor)
    height = max(FIGSIZE[1], 2.2 * nrows)
    fig, axes = plt.subplots(nrows, ncols, figsize=(FIGSIZE[0] if ncols == 1 else 11.0, height),
                             sharex=True, squeeze=False, layout="constrained")
    if info.is_quadrotor:  # column-major: positions in the first column, angles in the second
        flat = [axes[r][c] for c in range(ncols) for r in range(nrows)]
    else:
        flat = [axes[r][c] for r in range(nrows) for c in range(ncols)]
    target = info.targets.get(scenario)
    label_done: list = []
    for k, (ax, s) in enumerate(zip(flat, states)):
        for ctrl, color in colors.items():
            d = sub[sub["controller"].astype(str) == ctrl]
            if len(d):
                _draw_runs(ax, info, d, s, color, ctrl)
        if target is not None and s in info.state_names:
            ax.axhline(target[info.state_names.index(s)], color="k", ls="--", lw=1.2,
                       label="target" if k == 0 else None)
        _shade_bounds(ax, info.lower.get(s), info.upper.get(s), label_done)
        ax.set_ylabel(_unit(info, s))
        ax.grid(alpha=0.3)
    for ax in flat[len(states):]:
        ax.set_visible(False)
    for c in range(ncols):
        axes[nrows - 1][c].set_xlabel(info.time_label)
    handles, labels = [], []
    for ax in flat[:len(states)]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(3, len(labels)), fontsize=8, frameon=False)
    fig.suptitle(f"{scenario}: state trajectories ({info.env_id})", fontsize=11)
    return _save(fig, out)


def _start(info, scenario, sub, names):
    init = info.initial.get(scenario)
    if init is not None and len(init) == len(info.state_names):
        return [init[info.state_names.index(s)] for s in names]
    first = sub[sub["t"] == 0]
    return [float(first[s].iloc[0]) for s in names] if len(first) else None


def fig_phase(res, info, scenario, out: Path, colors) -> Path | None:
    """Phase plane of a 2-D state (Fig. 2 style): trajectories, the safe box, start and target."""
    names = info.state_names
    sub = res.steps[res.steps["scenario"].astype(str) == scenario]
    if len(names) != 2 or sub.empty or not all(s in sub for s in names):
        return None
    a, b = names
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    if all(k in info.lower and k in info.upper for k in names):
        corner = (info.lower[a], info.lower[b])
        w, h = info.upper[a] - info.lower[a], info.upper[b] - info.lower[b]
        ax.add_patch(Rectangle(corner, w, h, facecolor="tab:green", alpha=0.08, lw=0))
        ax.add_patch(Rectangle(corner, w, h, fill=False, edgecolor="tab:red", lw=1.6,
                               label="safe box (state constraints)"))
    else:
        for s, axline in ((a, ax.axvline), (b, ax.axhline)):
            for bd in (info.lower.get(s), info.upper.get(s)):
                if bd is not None:
                    axline(bd, color="tab:red", lw=1.5)
    for ctrl, color in colors.items():
        d = sub[sub["controller"].astype(str) == ctrl]
        runs = _runs(d)
        alpha = 0.9 if len(runs) <= MAX_LINES else 0.35
        for i, (_, g) in enumerate(runs):
            ax.plot(g[a], g[b], color=color, lw=1.3, alpha=alpha,
                    label=f"{ctrl} ({len(runs)} run{'s' if len(runs) != 1 else ''})" if i == 0 else None)
            ax.plot(g[a].iloc[-1], g[b].iloc[-1], "x", color=color, ms=6, alpha=alpha,
                    label=f"{ctrl}: final state" if i == 0 else None)
    start = _start(info, scenario, sub, names)
    if start is not None:
        ax.plot(*start, "o", color="k", ms=8, label="start", zorder=5)
    target = info.targets.get(scenario)
    if target is not None:
        ax.plot(target[0], target[1], "*", color="gold", mec="k", ms=16, label="target", zorder=5)
    ax.set_xlabel(_unit(info, a))
    ax.set_ylabel(_unit(info, b))
    ax.set_title(f"{scenario}: phase plane ({info.env_id})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return _save(fig, out)


def _box_edges(lo, hi):
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(corners[i] != corners[j]) == 1:
                edges.append((corners[i], corners[j]))
    return edges


def fig_path3d(res, info, scenario, out: Path, colors) -> Path | None:
    """Quadrotor: the 3-D path of every run inside the operating-region box (Fig. 3 style)."""
    pos = _quad_positions(info.state_names)
    sub = res.steps[res.steps["scenario"].astype(str) == scenario]
    if len(pos) != 3 or sub.empty or not all(s in sub for s in pos):
        return None
    fig = plt.figure(figsize=(8.0, 7.0))
    ax = fig.add_subplot(projection="3d")
    if all(s in info.lower and s in info.upper for s in pos):
        lo = [info.lower[s] for s in pos]
        hi = [info.upper[s] for s in pos]
        for i, (p0, p1) in enumerate(_box_edges(lo, hi)):
            ax.plot(*zip(p0, p1), color="tab:red", lw=1.0, alpha=0.7,
                    label="operating-region box" if i == 0 else None)
    for ctrl, color in colors.items():
        d = sub[sub["controller"].astype(str) == ctrl]
        runs = _runs(d)
        alpha = 0.9 if len(runs) <= MAX_LINES else 0.45
        for i, (_, g) in enumerate(runs):
            ax.plot(g[pos[0]], g[pos[1]], g[pos[2]], color=color, lw=1.4, alpha=alpha,
                    label=f"{ctrl} ({len(runs)} run{'s' if len(runs) != 1 else ''})" if i == 0 else None)
    start = _start(info, scenario, sub, pos)
    if start is not None:
        ax.scatter(*start, color="k", s=40, label="start", depthshade=False)
    target = info.targets.get(scenario)
    if target is not None:
        tv = [target[info.state_names.index(s)] for s in pos]
        ax.scatter(*tv, color="gold", edgecolors="k", marker="*", s=200, label="target", depthshade=False)
    for setter, s in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), pos):
        setter(_unit(info, s))
    ax.set_title(f"{scenario}: 3-D path ({info.env_id})")
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, out)


def fig_solve_times(res, info, timing: pd.DataFrame, out: Path, colors, names: dict) -> Path | None:
    """Box plots (log scale) of per-step wall and solver time per controller, in ms."""
    acted = acted_steps(res.steps)
    ctrls = [c for c in colors if (acted["controller"].astype(str) == c).any()] if len(acted) else []
    if not ctrls:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 5.0), sharey=True)
    dropped = False
    for ax, col, title in ((axes[0], "wall_time_s", "latency per step (around act)"),
                           (axes[1], "solver_time_s", "solver time per step (solver-reported)")):
        data, pos_ok = [], []
        for c in ctrls:
            v = 1e3 * acted.loc[acted["controller"].astype(str) == c, col].to_numpy(float)
            v = v[np.isfinite(v)]
            dropped |= bool(np.any(v <= 0))
            v = v[v > 0]
            data.append(v if v.size else np.array([np.nan]))
            pos_ok.append(bool(v.size))
        bp = ax.boxplot(data, whis=(0, 100), patch_artist=True, widths=0.5, tick_labels=ctrls, showmeans=True,
                        meanprops=dict(marker="o", markerfacecolor="white", markeredgecolor="k", markersize=6))
        for patch, c in zip(bp["boxes"], ctrls):
            patch.set_facecolor(colors[c])
            patch.set_alpha(0.5)
        for med in bp["medians"]:
            med.set_color("k")
        ax.set_yscale("log")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, which="both", axis="y")
        ax.tick_params(axis="x", labelrotation=15)
    paper_done = False
    for i, c in enumerate(ctrls):
        ref = paper_reference(info.env_id, names.get(c, c))
        if ref is None:
            continue
        lo, mean, hi = (1e3 * v for v in ref[0])
        axes[0].errorbar(i + 1.35, mean, yerr=[[mean - lo], [hi - mean]], fmt="D", color="k", capsize=4,
                         ms=5, label=None if paper_done else "paper Table I (min / mean / max)")
        paper_done = True
    axes[0].set_ylabel("time per step [ms] (log scale)")
    box_proxy = Patch(facecolor="0.7", edgecolor="k", label="ours: box = quartiles, whiskers = min / max")
    mean_proxy = Line2D([], [], marker="o", ls="none", markerfacecolor="white", markeredgecolor="k",
                        label="ours: mean")
    h, lab = axes[0].get_legend_handles_labels()
    axes[0].legend([box_proxy, mean_proxy] + h, [box_proxy.get_label(), mean_proxy.get_label()] + lab,
                   fontsize=8, loc="upper left")
    axes[1].set_ylabel("time per step [ms] (log scale)")
    axes[1].yaxis.set_tick_params(labelleft=True)
    note = " (non-positive times omitted on the log scale)" if dropped else ""
    fig.suptitle(f"Solve times per control step, all scenarios ({info.env_id}){note}", fontsize=11)
    fig.tight_layout()
    return _save(fig, out)


def fig_violation(res, info, scenario, out: Path, colors) -> Path | None:
    """Violation magnitude max(0, max_i (P x - q)_i) over time: median and 10-90 % band per controller."""
    sub = res.steps[res.steps["scenario"].astype(str) == scenario].copy()
    if sub.empty or "violation" not in sub:
        return None
    sub["violation_pos"] = np.maximum(0.0, sub["violation"].to_numpy(float))
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for ctrl, color in colors.items():
        d = sub[sub["controller"].astype(str) == ctrl]
        if d.empty:
            continue
        t, med, lo, hi = _band(d, "violation_pos")
        n = d["run_id"].nunique()
        ax.fill_between(info.times(t), lo, hi, color=color, alpha=0.25, linewidth=0)
        ax.plot(info.times(t), med, color=color, lw=1.8,
                label=f"{ctrl} (median, {_BAND[0]}-{_BAND[1]}% band, {n} run{'s' if n != 1 else ''})")
    ax.axhline(0.0, color="tab:green", lw=1.0, ls="--", label="no violation (0)")
    ax.set_xlabel(info.time_label)
    ax.set_ylabel("violation max(0, max_i (P x - q)_i) [state units]")
    ax.set_title(f"{scenario}: constraint violation over time ({info.env_id})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, out)


@dataclass
class TubeChoice:
    run_id: str
    controller: str
    t_plan: int
    robust: bool
    plan: pd.DataFrame
    realised: pd.DataFrame
    inside: int | None = None   # realised steps k = 1..T inside the tube (plan ± back-off), every box row
    checked: int = 0
    empty_from: dict = field(default_factory=dict)  # state -> first k where lower + back-off > upper - back-off
    negative_from: int | None = None  # first k with a negative back-off (a loosened constraint)
    negative_min: float = 0.0
    open_loop: bool = False  # realised = the true model's open-loop roll of the plan's inputs (plans.csv true_*)


def _backoffs(info: TaskInfo, plan: pd.DataFrame, s: str):
    """Back-off of the upper and of the lower box row of state ``s`` along the plan, in state units."""
    out = []
    for row in (info.upper_row.get(s), info.lower_row.get(s)):
        col = f"backoff_{row[0]}" if row else None
        out.append(plan[col].to_numpy(float) / row[1] if col in plan else None)
    return tuple(out)


def choose_tube(res, info, scenario) -> TubeChoice | None:
    """The plan drawn in the tube figure of ``scenario``.

    The first plan step (in ``plans.csv`` order) of a robust controller (one
    with some nonzero back-off in this scenario); without one, the first plan.
    """
    plans = res.plans
    if plans is None or plans.empty or "run_id" not in plans:
        return None
    sub = plans[plans["scenario"].astype(str) == scenario]
    if sub.empty:
        return None
    bcols = [c for c in sub.columns if c.startswith("backoff_")]
    robust_ctrls = set()
    if bcols:
        nz = sub[bcols].abs().fillna(0).to_numpy().max(axis=1) > 0
        robust_ctrls = set(sub.loc[nz, "controller"].astype(str))
    pick = sub[sub["controller"].astype(str).isin(robust_ctrls)] if robust_ctrls else sub
    first = pick.iloc[0]
    run_id, t_plan = str(first["run_id"]), int(first["t"])
    plan = sub[(sub["run_id"].astype(str) == run_id) & (sub["t"] == t_plan)].sort_values("k")
    horizon = int(plan["k"].max())
    true_cols = [f"true_{s}" for s in info.state_names if f"true_{s}" in plan and plan[f"true_{s}"].notna().all()]
    if true_cols and len(true_cols) == len(info.state_names):
        # the honest comparison: the true system under the plan's own inputs, from the same state
        realised = pd.DataFrame({"run_id": run_id, "t": t_plan + plan["k"].to_numpy(int),
                                 **{s: plan[f"true_{s}"].to_numpy(float) for s in info.state_names}})
        open_loop = True
    else:
        # older results without the roll: the closed loop, which re-plans after k = 1
        steps = res.steps
        realised = steps[(steps["run_id"].astype(str) == run_id) & (steps["t"] >= t_plan)
                         & (steps["t"] <= t_plan + horizon)].sort_values("t")
        open_loop = False
    choice = TubeChoice(run_id, str(first["controller"]), t_plan, bool(robust_ctrls), plan, realised,
                        open_loop=open_loop)
    if bcols:
        b = plan[bcols].to_numpy(float)
        neg = np.flatnonzero(np.nanmin(b, axis=1) < 0)
        if neg.size:
            choice.negative_from = int(plan["k"].to_numpy()[neg[0]])
            choice.negative_min = float(np.nanmin(b))
    for s in info.state_names:
        gu, gl = _backoffs(info, plan, s)
        if s in info.upper and s in info.lower and gu is not None and gl is not None:
            empty = np.flatnonzero(info.lower[s] + gl > info.upper[s] - gu)
            if empty.size:
                choice.empty_from[s] = int(plan["k"].to_numpy()[empty[0]])
    # tube check on the box rows: plan_j - Gamma_lower <= x_j <= plan_j + Gamma_upper
    rows = [(s, info.upper_row.get(s), +1) for s in info.state_names] + \
           [(s, info.lower_row.get(s), -1) for s in info.state_names]
    rows = [(s, r, sign) for s, r, sign in rows if r is not None and f"backoff_{r[0]}" in plan and s in plan]
    if rows and len(realised):
        real = realised.set_index("t")
        inside = checked = 0
        for _, pr in plan.iterrows():
            k = int(pr["k"])
            if k == 0 or (t_plan + k) not in real.index:
                continue
            ok = True
            for s, (i, scale), sign in rows:
                gam = float(pr[f"backoff_{i}"]) / scale
                dev = sign * (float(real.loc[t_plan + k, s]) - float(pr[s]))
                ok &= bool(dev <= gam + 1e-12)
            inside += ok
            checked += 1
        choice.inside, choice.checked = inside, checked
    return choice


def fig_tube(res, info, scenario, choice: TubeChoice, out: Path, colors) -> Path | None:
    """The planned trajectory, its back-off (tightened bounds, tube) and the realised trajectory."""
    plan, real = choice.plan, choice.realised
    names = [s for s in (info.constrained() or info.state_names) if s in plan.columns]
    if info.is_quadrotor:
        names = [s for s in _quad_positions(info.state_names) if s in plan.columns]
    names = names[:_MAX_PANELS]
    if not names:
        return None
    nrows, ncols = _grid(len(names), False)
    fig, axes = plt.subplots(nrows, ncols, figsize=(FIGSIZE[0] if ncols == 1 else 11.0,
                                                    max(FIGSIZE[1], 2.4 * nrows)), sharex=True, squeeze=False,
                             layout="constrained")
    flat = [axes[r][c] for c in range(ncols) for r in range(nrows)]
    color = colors.get(choice.controller, "tab:blue")
    tp = info.times(choice.t_plan + plan["k"].to_numpy(float))
    label_done: list = []
    for ax, s in zip(flat, names):
        xp = plan[s].to_numpy(float)
        gu, gl = _backoffs(info, plan, s)
        if gu is not None or gl is not None:
            ax.fill_between(tp, xp - (gl if gl is not None else 0.0), xp + (gu if gu is not None else 0.0),
                            color=color, alpha=0.18, lw=0, label="tube: plan ± back-off")
        ax.plot(tp, xp, "o--", color=color, ms=4, lw=1.8, zorder=4,
                label=f"planned (surrogate) trajectory, {choice.controller}")
        if len(real):
            ax.plot(info.times(real["t"]), real[s].to_numpy(float), "s-", color="k", ms=3, lw=1.5,
                    label=("true system under the plan's inputs (open loop)" if choice.open_loop
                           else "realised closed-loop trajectory (re-planned every step)"))
        hi, lo = info.upper.get(s), info.lower.get(s)
        tight = "tightened bound (upper - back-off, lower + back-off)"
        if hi is not None and gu is not None:
            ax.plot(tp, hi - gu, "v-", color="tab:purple", ms=4, lw=1.4, label=tight)
        if lo is not None and gl is not None:
            ax.plot(tp, lo + gl, "^-", color="tab:purple", ms=4, lw=1.4,
                    label=None if (hi is not None and gu is not None) else tight)
        target = info.targets.get(scenario)
        shown = [xp, [b for b in (lo, hi) if b is not None]]
        if len(real):
            shown.append(real[s].to_numpy(float))
        if target is not None and s in info.state_names:
            tv = float(target[info.state_names.index(s)])
            ax.axhline(tv, color="k", ls="--", lw=1.0, label="target")
            shown.append([tv])
        # the window holds the plan, the realised states, the bounds and the target; a back-off
        # larger than that is clipped and said so (it would otherwise flatten everything else)
        vals = np.concatenate([np.asarray(v, float).ravel() for v in shown])
        vals = vals[np.isfinite(vals)]
        if vals.size:
            w_lo, w_hi = vals.min(), vals.max()
            pad = 0.15 * (w_hi - w_lo if w_hi > w_lo else 1.0)
            w_lo, w_hi = w_lo - pad, w_hi + pad
            ax.set_ylim(w_lo, w_hi)
            drawn = [v for v in (xp - gl if gl is not None else None, xp + gu if gu is not None else None,
                                 hi - gu if hi is not None and gu is not None else None,
                                 lo + gl if lo is not None and gl is not None else None) if v is not None]
            if any(np.any((d < w_lo) | (d > w_hi)) for d in drawn):
                big = max(float(np.nanmax(np.abs(g))) for g in (gu, gl) if g is not None)
                ax.text(0.01, 0.03, f"back-off leaves the plotted range (largest |back-off|: {fmt(big)})",
                        transform=ax.transAxes, fontsize=8, color="tab:purple", va="bottom",
                        bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
        k_empty = choice.empty_from.get(s)
        if k_empty is not None:
            ax.text(0.99, 0.03, f"tightened interval empty from k = {k_empty}", transform=ax.transAxes,
                    fontsize=8, color="tab:purple", ha="right", va="bottom",
                    bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
        _shade_bounds(ax, lo, hi, label_done, pad_frac=0.0)
        ax.set_ylabel(_unit(info, s))
        ax.grid(alpha=0.3)
    for ax in flat[len(names):]:
        ax.set_visible(False)
    for c in range(ncols):
        axes[nrows - 1][c].set_xlabel(info.time_label)
    handles, labels = [], []
    for ax in flat[:len(names)]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    when = f"t = {fmt(float(info.times(choice.t_plan)))} s" if info.dt else f"step {choice.t_plan}"
    fig.suptitle(f"{scenario}: plan at {when} and its back-off tube ({choice.run_id})", fontsize=11)
    return _save(fig, out)
