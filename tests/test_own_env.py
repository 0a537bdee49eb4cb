"""The README's one-file example: a user's env and controller, named "module:EnvId" and "module:Class", via the CLI."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _block(first_line: str) -> str:
    """The README's fenced code block whose first line is ``first_line``."""
    for body in re.findall(r"```[a-z]*\n(.*?)```", README.read_text(), flags=re.S):
        if body.startswith(first_line + "\n"):
            return body
    raise AssertionError(f"README has no code block starting with {first_line!r}")


def test_own_env_and_controller_run_through_the_cli(tmp_path):
    (tmp_path / "mycart.py").write_text(_block("# mycart.py"))
    (tmp_path / "mycart.yaml").write_text(_block("# mycart.yaml"))
    env = {**os.environ, "PYTHONPATH": str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-m", "rkmpc_bench.cli", "run", "mycart.yaml", "-o", "out", "--no-report",
                           "--no-progress"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ep = pd.read_csv(tmp_path / "out" / "episodes.csv")
    assert set(ep["controller"]) == {"nominal-kmpc", "rkmpc", "mycart:Brake"}
    assert (ep["error"].astype("string").fillna("") == "").all(), ep["error"].tolist()
    assert (ep["env"] == "mycart:Cart-v0").all() and len(ep) == 6
    scen = pd.read_csv(tmp_path / "out" / "scenarios.csv")
    assert "no true model" in str(scen["status_violation"].iloc[0])


def test_a_module_that_registers_nothing_is_a_clear_error(tmp_path, tiny_config):
    from rkmpc_bench.config import ConfigError, parse_experiment, validate_experiment

    (tmp_path / "emptymod.py").write_text("X = 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        tiny_config["env"] = {"id": "emptymod:Nothing-v0"}
        with pytest.raises(ConfigError, match="module 'emptymod' registers no env 'Nothing-v0'"):
            validate_experiment(parse_experiment(tiny_config))
        tiny_config["env"] = {"id": "no_such_module_xyz:Cart-v0"}
        with pytest.raises(ConfigError, match="cannot import module 'no_such_module_xyz'"):
            validate_experiment(parse_experiment(tiny_config))
    finally:
        sys.path.remove(str(tmp_path))
