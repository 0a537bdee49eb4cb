"""rkmpc-bench reproduce: every committed results folder has the command that regenerates it."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from rkmpc_bench.cli import build_parser, main
from rkmpc_bench.config import shipped_configs
from rkmpc_bench.reproduce import REFERENCE, commands_for

ROOT = Path(__file__).resolve().parents[1]


def _committed_targets() -> set[str]:
    """The committed results folders (and the bench files), from git."""
    files = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    out = set()
    for f in files:
        parts = Path(f).parts
        if parts[1] == "bench":
            if len(parts) > 3 and (ROOT / "results" / "bench" / parts[2] / "run.sh").exists():
                continue   # two checkouts of the code compared by the folder's own run.sh (reproduce's docstring)
            if f.endswith(".csv"):
                out.add(f)
        elif parts[1] in ("paper", "conformal_variants"):
            out.add("/".join(parts[:3]))
        else:
            out.add("/".join(parts[:2]))
    return out


def test_every_committed_results_folder_has_its_command():
    targets = {e.target for e in REFERENCE}
    assert _committed_targets() <= targets, sorted(_committed_targets() - targets)
    for e in REFERENCE:
        assert (ROOT / e.target).exists(), f"{e.target}: listed but not committed"


def test_the_commands_parse_and_name_shipped_configs():
    shipped = shipped_configs()
    for command in commands_for():
        if command[0] == "python":
            assert (ROOT / command[1]).is_file()
            continue
        assert command[0] == "rkmpc-bench"
        args = build_parser(list(command[1:])).parse_args(list(command[1:]))
        if args.command in ("run", "sweep", "bench"):
            assert args.config in shipped, command


def test_list_prints_and_only_filters(capsys):
    assert main(["reproduce", "--list", "--only", "results/vanderpol"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == ["rkmpc-bench run vanderpol -o results/vanderpol --overwrite --no-progress"]
    assert main(["reproduce", "--list", "--only", "results/nowhere"]) == 2
    assert "results/nowhere" in capsys.readouterr().err
