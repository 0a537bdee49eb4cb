"""``rkmpc-bench reproduce``: regenerate every committed results folder with the command that made it.

The README cites each committed folder under ``results/`` with the command
that regenerates it; :data:`REFERENCE` is that list in one place, in the
order to run it (the paper suite first, the long sweeps last).
``rkmpc-bench reproduce --list`` prints the commands; ``rkmpc-bench
reproduce`` runs them all, one after another (well over an hour on 2 cores: the data
budget sweep alone took 14-19 minutes); ``--only results/vanderpol``
runs the ones for the folders named. Every ``run`` and ``sweep`` replaces
its folder as a whole (``--overwrite``; the sweeps recompute every job,
``--force``, rather than reuse shards an earlier version of the code left), so
``git diff results/`` then shows what changed; timing columns always differ.

Three entries are scripts, not CLI commands: the quadrotor model check
(``benchmarks/bench_quadrotor_model.py``), the vector-env speed
benchmark, and the check that the default ``nominal_test_steps: auto``
left the Duffing and Van der Pol folders as committed
(``benchmarks/check_unchanged.py``, the last command of ``results/recovery``;
it compares with the committed folders, so it runs after any of them is
regenerated); the CLI start-up figures (``results/bench/cli_startup.txt``)
come from an external timing tool and are not regenerated here, and
the folders of ``results/bench/`` with a ``run.sh`` (``side_by_side/``,
``prepared_daqp/``, ``default_test/``) compare two checkouts of the code (one before a change,
in its own worktree and environment, and one after), which one checkout
cannot regenerate: each ``run.sh`` takes both and says how.
"""
from __future__ import annotations

import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Entry", "REFERENCE", "commands_for", "add_cli", "cmd_reproduce"]


@dataclass(frozen=True)
class Entry:
    """One committed results folder (or file) and the commands that regenerate it, in order."""

    target: str
    commands: tuple[tuple[str, ...], ...]


def _run(config: str, folder: str) -> tuple[str, ...]:
    return ("rkmpc-bench", "run", config, "-o", folder, "--overwrite", "--no-progress")


def _sweep(config: str, folder: str) -> tuple[tuple[str, ...], ...]:
    # --force: shards left by other code are recomputed, not reused (the job ids do not hash the code)
    return (("rkmpc-bench", "sweep", config, "-o", folder, "--workers", "2", "--overwrite", "--force",
             "--no-progress"),
            ("rkmpc-bench", "report", folder))


#: Every committed results folder and how it is made (README, Results).
REFERENCE: tuple[Entry, ...] = (
    Entry("results/paper/duffing_paper", (_run("duffing_paper", "results/paper/duffing_paper"),)),
    Entry("results/paper/quadrotor_waypoint", (_run("quadrotor_waypoint", "results/paper/quadrotor_waypoint"),)),
    Entry("results/duffing_stress", (_run("duffing_stress", "results/duffing_stress"),)),
    Entry("results/vanderpol", (_run("vanderpol", "results/vanderpol"),)),
    Entry("results/quadrotor_waypoint_more_data",
          (_run("quadrotor_waypoint_more_data", "results/quadrotor_waypoint_more_data"),)),
    Entry("results/conformal_variants/duffing", (_run("conformal_variants", "results/conformal_variants/duffing"),)),
    Entry("results/conformal_variants/vanderpol",
          (_run("conformal_variants_vanderpol", "results/conformal_variants/vanderpol"),)),
    Entry("results/conformal_variants/quadrotor",
          (_run("conformal_variants_quadrotor", "results/conformal_variants/quadrotor"),)),
    Entry("results/lipschitz_ablations", (_run("lipschitz_ablations", "results/lipschitz_ablations"),)),
    Entry("results/qp_variants", (_run("qp_variants", "results/qp_variants"),)),
    Entry("results/daqp_warm", (_run("daqp_warm", "results/daqp_warm/duffing"),
                                _run("daqp_warm_quadrotor", "results/daqp_warm/quadrotor"))),
    Entry("results/quadrotor_unseen_seeds", (_run("quadrotor_unseen_seeds", "results/quadrotor_unseen_seeds"),)),
    Entry("results/quadrotor_speed_limit", (_run("quadrotor_speed_limit", "results/quadrotor_speed_limit"),)),
    Entry("results/quadrotor_speed_limit_variants",
          (_run("quadrotor_speed_limit_variants", "results/quadrotor_speed_limit_variants"),)),
    Entry("results/target_near_onset", (_run("target_near_onset", "results/target_near_onset"),)),
    Entry("results/online_scores", (_run("online_scores", "results/online_scores/duffing"),
                                    _run("online_scores_vanderpol", "results/online_scores/vanderpol"))),
    Entry("results/recovery", tuple(_run(config, f"results/recovery/{folder}") for config, folder in (
        ("recovery", "duffing"), ("recovery_vanderpol", "vanderpol"),
        ("recovery_quadrotor", "quadrotor_speed_limit"), ("recovery_quadrotor_waypoint", "quadrotor_waypoint"),
        ("recovery_unseen", "duffing_unseen"), ("recovery_vanderpol_unseen", "vanderpol_unseen"),
        ("recovery_quadrotor_unseen", "quadrotor_speed_limit_unseen"),
        ("recovery_auto_quadrotor", "auto/quadrotor_speed_limit"),
        ("recovery_auto_quadrotor_unseen", "auto/quadrotor_speed_limit_unseen"),
        ("recovery_auto", "auto/duffing"), ("recovery_auto_unseen", "auto/duffing_unseen"),
        ("recovery_auto_vanderpol", "auto/vanderpol"))) + (
        ("python", "benchmarks/check_unchanged.py", "-o", "results/recovery/auto/unchanged.txt"),)),
    Entry("results/quadrotor_model", (("python", "benchmarks/bench_quadrotor_model.py"),)),
    Entry("results/bench/vector_env.txt", (("python", "benchmarks/bench_vector_env.py"),)),
    Entry("results/bench/duffing_paper.csv",
          (("rkmpc-bench", "bench", "duffing_paper", "--seeds", "3", "-o", "results/bench/duffing_paper.csv"),)),
    Entry("results/bench/quadrotor_waypoint_more_data.csv",
          (("rkmpc-bench", "bench", "quadrotor_waypoint_more_data", "--seeds", "2", "-o",
            "results/bench/quadrotor_waypoint_more_data.csv"),)),
    Entry("results/duffing_seeds", _sweep("duffing_seeds", "results/duffing_seeds")),
    Entry("results/duffing_data_budget", _sweep("duffing_data_budget", "results/duffing_data_budget")),
)


def commands_for(only=()) -> list[tuple[str, ...]]:
    """The commands of the entries whose target is in ``only`` (all when empty), in :data:`REFERENCE` order."""
    wanted = {str(Path(t)) for t in only}
    known = {e.target for e in REFERENCE}
    unknown = sorted(wanted - known)
    if unknown:
        from .cli import UsageError

        raise UsageError(f"--only: not a reproducible results folder: {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(known))})")
    return [c for e in REFERENCE if not wanted or e.target in wanted for c in e.commands]


def _argv(command: tuple[str, ...]) -> list[str]:
    """The process to start for one command: this interpreter for ``python`` and ``rkmpc-bench``."""
    if command[0] == "rkmpc-bench":
        return [sys.executable, "-m", "rkmpc_bench.cli", *command[1:]]
    if command[0] == "python":
        return [sys.executable, *command[1:]]
    return list(command)


def cmd_reproduce(args) -> int:
    commands = commands_for(args.only or ())
    if args.list:
        for c in commands:
            print(shlex.join(c))
        return 0
    for i, c in enumerate(commands, 1):
        print(f"[{i}/{len(commands)}] {shlex.join(c)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(_argv(c))
        print(f"[{i}/{len(commands)}] exit {rc} after {time.perf_counter() - t0:.0f} s", flush=True)
        if rc != 0:
            print(f"rkmpc-bench: error: `{shlex.join(c)}` failed (exit {rc}); stopped", file=sys.stderr)
            return rc
    return 0


def add_cli(subparsers) -> None:
    """Add ``reproduce [--list] [--only FOLDER ...]`` to the ``rkmpc-bench`` parser."""
    p = subparsers.add_parser("reproduce", help="regenerate every committed results folder (--list: print the commands)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--list", action="store_true", help="print the commands, run nothing")
    p.add_argument("--only", nargs="+", metavar="FOLDER", help="only the entries for these results folders")
    p.set_defaults(func=cmd_reproduce)
