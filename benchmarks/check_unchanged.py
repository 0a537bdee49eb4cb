"""Check that rkmpc's default ``nominal_test_steps: auto`` leaves the committed Duffing and Van der Pol folders as they are.

The default of the tube-prefix layer's test changed from the one-step test
to each constraint row's response delay (``controllers/rkmpc.py``, item 7).
On the quadrotor under its speed limit that changes the flights, and those
folders were regenerated. Here each Duffing and Van der Pol folder made
with the one-step test is checked instead of regenerated: only the
controllers the change can touch are rerun (the ``rkmpc`` family with the
calibrated tube and no explicit ``nominal_test_steps``; the others do not
read it), without certificates or report, into a temporary folder, and
their ``episodes.csv`` rows are compared with the committed ones in every
non-timing column (rms error, tracking cost, violations, certified and
tube-validity rates, fallback counts, ...). A sweep's grid point is run as
its own config. Every line says SAME or lists the columns that differ; the
exit code is 1 if any does.

usage: python benchmarks/check_unchanged.py [-o results/recovery/auto/unchanged.txt] [--only CONFIG ...]
"""
from __future__ import annotations

import argparse
import copy
import inspect
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from rkmpc_bench.controllers.registry import resolve_controller
from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC

ROOT = Path(__file__).resolve().parents[1]

#: (config, committed folder, grid point of a sweep as ``section.field=value`` or None)
CHECKS = (
    ("duffing_paper", "results/paper/duffing_paper", None),
    ("duffing_stress", "results/duffing_stress", None),
    ("vanderpol", "results/vanderpol", None),
    ("conformal_variants", "results/conformal_variants/duffing", None),
    ("conformal_variants_vanderpol", "results/conformal_variants/vanderpol", None),
    ("daqp_warm", "results/daqp_warm/duffing", None),
    ("online_scores", "results/online_scores/duffing", None),
    ("online_scores_vanderpol", "results/online_scores/vanderpol", None),
    ("target_near_onset", "results/target_near_onset", None),
    ("lipschitz_ablations", "results/lipschitz_ablations", None),
    ("qp_variants", "results/qp_variants", None),
    ("duffing_seeds", "results/duffing_seeds", None),
)
# results/duffing_data_budget is not here: this check found it stale for another reason (it had not been swept since
# the longest-segment calibration; its rkmpc rows differed in calibration_scores and c_hat_offline, fixed at fit), so
# it was swept again with the new default instead (README, "When no tube holds"). check(..., point="data.trajectories=N")
# checks one grid point of a sweep.

TIMING = ("time", "_ms", "latency", "deadline", "cycle", "wall", "cpu", "solver_time", "update_time")
NOT_COMPARED = ("run_id", "point_id", "env", "excess_violation", "cost_regret")   # ids; certificate columns


def touched(controllers: list, defaults: dict) -> list:
    """The controller entries whose behaviour the default ``nominal_test_steps`` can change.

    Those of the ``rkmpc`` family (a :class:`RobustKoopmanMPC`, registered or ``module:Class``) that run the
    calibrated tube, the config's or else their class's own default, and do not set the test themselves.
    """
    out = []
    for c in controllers:
        cls = resolve_controller(c["name"])
        if not issubclass(cls, RobustKoopmanMPC):
            continue
        params = {**defaults, **(c.get("params") or {})}
        tube = params.get("tube", inspect.signature(cls.__init__).parameters["tube"].default)
        if tube == "conformal" and "nominal_test_steps" not in params:
            out.append(c)
    return out


def differing_columns(committed: pd.DataFrame, rerun: pd.DataFrame) -> list[str]:
    """The non-timing columns in which the rows of the same (scenario, seed, controller) differ, with counts."""
    cols = [c for c in rerun.columns if c in committed.columns and c not in NOT_COMPARED
            and not any(t in c for t in TIMING)]
    keys = ["scenario", "seed", "controller"]
    m = committed[cols].copy().merge(rerun[cols].copy(), on=keys, how="outer", suffixes=("_a", "_b"), indicator=True)
    out = [] if (m["_merge"] == "both").all() else [f"rows {m['_merge'].value_counts().to_dict()}"]
    for c in cols:
        if c in keys:
            continue
        a, b = m[c + "_a"], m[c + "_b"]
        same = (a == b) | (a.isna() & b.isna())
        try:
            same |= np.isclose(a.astype(float), b.astype(float), rtol=1e-9, atol=1e-12)
        except (TypeError, ValueError):
            pass
        if not same.all():
            out.append(f"{c} ({int((~same).sum())} rows)")
    return out


def check(config: str, folder: str, point: str | None, work: Path) -> tuple[bool, str]:
    raw = yaml.safe_load((ROOT / "configs" / f"{config}.yaml").read_text())
    keep = touched(raw["controllers"], raw.get("controller_defaults") or {})
    tag = config + (f" [{point}]" if point else "")
    if not keep:
        return True, f"{tag} -> {folder}: no controller reads the default (Lipschitz tube, explicit test, other kinds)"
    new = copy.deepcopy(raw)
    new["controllers"], new["name"] = keep, config
    new.pop("sweep", None)
    committed = pd.read_csv(ROOT / folder / "episodes.csv")
    if point:
        key, value = point.split("=")
        section, field = key.split(".")
        new[section][field] = int(value)
        committed = committed[committed[key] == int(value)]
    labels = [c.get("label", c["name"]) for c in keep]
    committed = committed[committed["controller"].isin(labels)]
    path = work / f"{config}-{len(list(work.iterdir()))}.yaml"
    path.write_text(yaml.safe_dump(new, sort_keys=False))
    out = path.with_suffix("")
    rc = subprocess.call([sys.executable, "-m", "rkmpc_bench.cli", "run", str(path), "-o", str(out), "--overwrite",
                          "--no-progress", "--no-report", "--no-certify"], stdout=subprocess.DEVNULL)
    if rc:
        return False, f"{tag} -> {folder}: the run failed (exit {rc})"
    rerun = pd.read_csv(out / "episodes.csv")
    bad = differing_columns(committed, rerun)
    what = f"{tag} -> {folder}: {len(rerun)} episodes of {', '.join(labels)}: "
    return not bad, what + ("SAME" if not bad else "DIFFERENT in " + "; ".join(bad))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", help="also write the lines to this file")
    p.add_argument("--only", nargs="+", metavar="CONFIG", help="only these configs")
    args = p.parse_args(argv)
    checks = [c for c in CHECKS if not args.only or c[0] in args.only]
    lines, ok = [], True
    with tempfile.TemporaryDirectory() as tmp:
        for config, folder, point in checks:
            same, line = check(config, folder, point, Path(tmp))
            ok &= same
            lines.append(line)
            print(line, flush=True)
    if args.output:
        Path(args.output).write_text("\n".join([__doc__.splitlines()[0], "", *lines,
                                                "", "all SAME" if ok else "some DIFFERENT"]) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
