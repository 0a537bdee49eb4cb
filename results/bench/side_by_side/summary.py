"""The median over the rounds of run.sh of each controller's figures, before and after (ms per step)."""
import sys
from pathlib import Path

import pandas as pd

out = Path(sys.argv[1])
COLS = {"wall_mean_ms": "latency mean", "wall_median_ms": "median", "wall_max_ms": "max",
        "max_over_median": "max/median", "solver_mean_ms": "solver mean", "own_mean_ms": "own work",
        "update_mean_ms": "update mean", "cycle_mean_ms": "cycle mean"}
for env in ("duffing", "quadrotor"):
    rows = []
    for when in ("before", "after"):
        files = sorted(out.glob(f"{when}_{env}_*.csv"))
        df = pd.concat([pd.read_csv(f).assign(round=i) for i, f in enumerate(files)])
        keep = [c for c in COLS if c in df.columns]
        med = df.groupby("controller", sort=False)[keep].median()
        med.insert(0, "code", when)
        med.insert(1, "rounds", len(files))
        rows.append(med)
    table = pd.concat(rows).reset_index().sort_values(["controller", "code"], ascending=[True, False], kind="stable")
    print(f"== {env}: median over the rounds\n" + table.rename(columns=COLS).to_string(index=False, float_format="%.3f") + "\n")
