#!/bin/bash
# The default test of the tube-prefix layer (nominal_test_steps: auto) side by side with the code before it:
# the one-step test at 3e950a7 and the response delays at 6a2a806, each in its own worktree and virtual
# environment, interleaved round by round by ../side_by_side/run.sh, which writes here.
# usage: run.sh BEFORE_VENV BEFORE_TREE AFTER_VENV AFTER_TREE [ROUNDS]   (this folder: 3 rounds)
here=$(cd "$(dirname "$0")" && pwd)
OUT="$here" exec bash "$here/../side_by_side/run.sh" "$@"
