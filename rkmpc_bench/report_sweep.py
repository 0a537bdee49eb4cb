"""Figures of a sweep over the data budget: safety and reach against ``N_D``.

One figure per scenario group of the sweep config (``sweep.groups``; without
groups, one per scenario): the violating-run rate and the reached-target rate
against the number of training transitions ``N_D``, one line per controller,
with 95% Wilson bands over the group's runs (seeds pooled over the group's
scenarios). The reference of what was achievable comes from the scenario
certificates (``scenarios.csv``): the least achievable violating-run rate of a
group is the share of its scenarios that no input sequence keeps safe
(unavoidable ones), drawn as a dashed black line; privileged controllers
(``oracle-nmpc``), when the sweep ran one, are drawn in black as well.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["budget_table", "write_budget_figures"]


def _wilson(k: int, n: int) -> tuple[float, float]:
    from rkmpc_bench.metrics import wilson_interval

    return wilson_interval(int(k), int(n))


def budget_table(episodes: pd.DataFrame, groups: dict) -> pd.DataFrame:
    """Pooled rates per group x controller x ``N_D`` (the figures' data).

    ``N_D`` is the median ``n_train`` of the point's episodes. Columns:
    ``group, controller, privileged, N_D, runs, violating_runs, violation_rate(_lo/_hi),
    reached_runs, reach_rate(_lo/_hi)``.
    """
    ok = episodes[episodes["error"].fillna("").astype(str) == ""].copy()
    if "point_id" not in ok:
        ok["point_id"] = "p0"
    nd = ok.groupby("point_id")["n_train"].median()
    ok["N_D"] = ok["point_id"].map(nd).astype(int)
    rows = []
    for gname, names in groups.items():
        sub = ok[ok["scenario"].astype(str).isin(names)]
        for (ctrl, n_d), grp in sub.groupby(["controller", "N_D"], sort=False):
            n = len(grp)
            viol = int((grp["violating_steps"] > 0).sum())
            reach = int(grp["reached_target"].astype(str).str.lower().isin(["true", "1"]).sum())
            v_lo, v_hi = _wilson(viol, n)
            r_lo, r_hi = _wilson(reach, n)
            priv = bool(grp["privileged"].astype(str).str.lower().isin(["true", "1"]).any()) if "privileged" in grp else False
            rows.append({"group": gname, "controller": ctrl, "privileged": priv, "N_D": int(n_d), "runs": n,
                         "violating_runs": viol, "violation_rate": viol / n, "violation_rate_lo": v_lo,
                         "violation_rate_hi": v_hi, "reached_runs": reach, "reach_rate": reach / n,
                         "reach_rate_lo": r_lo, "reach_rate_hi": r_hi})
    return pd.DataFrame(rows).sort_values(["group", "controller", "N_D"], kind="stable").reset_index(drop=True)


def _achievable(scenarios: pd.DataFrame | None, names: list[str]) -> float | None:
    """Least achievable violating-run rate of a group: the share of its unavoidable scenarios."""
    if scenarios is None or not len(scenarios) or "min_violation" not in scenarios:
        return None
    sc = scenarios.drop_duplicates("scenario").set_index("scenario")["min_violation"]
    vals = [sc.get(n, np.nan) for n in names]
    if any(pd.isna(v) for v in vals):
        return None
    return float(np.mean([v > 0 for v in vals]))


def write_budget_figures(results_dir, groups: dict | None = None) -> list[tuple[str, Path]]:
    """Write ``figures/data_budget_<group>.png`` and ``data_budget.csv`` of a sweep folder.

    Returns ``(group, path)`` per figure. ``groups`` defaults to the sweep
    config's ``sweep.groups`` (``config.yaml``), else one group per scenario.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import yaml

    from rkmpc_bench.io import write_csv_atomic

    path = Path(results_dir)
    episodes = pd.read_csv(path / "episodes.csv")
    scen_path = path / "scenarios.csv"
    scenarios = pd.read_csv(scen_path) if scen_path.is_file() else None
    if groups is None:
        cfg = yaml.safe_load((path / "config.yaml").read_text()) or {}
        groups = ((cfg.get("sweep") or {}).get("groups")) or {}
    if not groups:
        groups = {str(s): [str(s)] for s in pd.unique(episodes["scenario"])}
    tab = budget_table(episodes, groups)
    write_csv_atomic(tab, path / "data_budget.csv")
    fig_dir = path / "figures"
    fig_dir.mkdir(exist_ok=True)
    ctrls = list(dict.fromkeys(tab["controller"]))
    cmap = plt.get_cmap("tab10")
    colors = {c: cmap(i % 10) for i, c in enumerate(ctrls)}
    out = []
    for gname, names in groups.items():
        g = tab[tab["group"] == gname]
        if g.empty:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2), sharex=True)
        for ax, col, title in ((axes[0], "violation_rate", "violating-run rate"),
                               (axes[1], "reach_rate", "reached-target rate")):
            for c in ctrls:
                d = g[g["controller"] == c].sort_values("N_D")
                if d.empty:
                    continue
                priv = bool(d["privileged"].any())
                color = "k" if priv else colors[c]
                ax.plot(d["N_D"], d[col], "o-" if not priv else "s:", color=color, lw=1.6, ms=4,
                        label=f"{c} (privileged)" if priv else c)
                ax.fill_between(d["N_D"], d[f"{col}_lo"], d[f"{col}_hi"], color=color, alpha=0.12, lw=0)
            if col == "violation_rate":
                best = _achievable(scenarios, names)
                if best is not None:
                    ax.axhline(best, color="k", ls="--", lw=1.2,
                               label="least achievable (certificates: share of unavoidable scenarios)")
            ax.set_xscale("log", base=2)
            ax.set_xticks(sorted(g["N_D"].unique()))
            ax.set_xticklabels([str(v) for v in sorted(g["N_D"].unique())])
            ax.set_ylim(-0.03, 1.03)
            ax.set_xlabel("training transitions N_D")
            ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
        runs = int(g["runs"].max())
        axes[0].legend(fontsize=7, loc="best")
        fig.suptitle(f"Data budget, group '{gname}' ({', '.join(names)}): {runs} runs per point, "
                     "95% Wilson bands", fontsize=10)
        fig.tight_layout()
        p = fig_dir / f"data_budget_{gname}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        out.append((gname, p))
    return out
