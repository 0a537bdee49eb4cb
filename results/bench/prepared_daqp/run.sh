#!/bin/bash
# DAQP's factorisation moved from rkmpc's act to its update (Solver.prepare), measured side by side on one
# machine: the code before (commit 929acaf) and after (708259b), each in its own worktree and virtual
# environment, interleaved round by round, then summarised by ../side_by_side/summary.py (the median over
# the rounds of each figure). The after code also runs the bench's rkmpc-warm entry (reuse: true).
# The order alternates (before first in odd rounds, after first in even ones), so that a drift of the
# machine within a round does not fall on one side.
# usage: run.sh BEFORE_VENV BEFORE_TREE AFTER_VENV AFTER_TREE [DUFFING_ROUNDS] [QUADROTOR_ROUNDS]
set -e
out=$(cd "$(dirname "$0")" && pwd)
run() {  # venv tree label config seeds extra...
  . "$1/bin/activate"; (cd "$2" && rkmpc-bench bench "$4" --seeds "$5" --no-baseline --no-progress "${@:6}" \
      -o "$out/$3.csv" > "$out/$3.txt" 2>&1); deactivate
}
pair() {  # round config seeds name: both codes, in the round's order
  if (( $1 % 2 )); then
    run "$V1" "$T1" "before_$4_$1" "$2" "$3" --controllers rkmpc; run "$V2" "$T2" "after_$4_$1" "$2" "$3" --controllers rkmpc
  else
    run "$V2" "$T2" "after_$4_$1" "$2" "$3" --controllers rkmpc; run "$V1" "$T1" "before_$4_$1" "$2" "$3" --controllers rkmpc
  fi
}
V1=$1; T1=$2; V2=$3; T2=$4
for round in $(seq 1 "${6:-4}"); do pair "$round" quadrotor_waypoint_more_data 2 quadrotor; done
for round in $(seq 1 "${5:-4}"); do pair "$round" duffing_paper 3 duffing; done
. "$3/bin/activate"; python "$out/../side_by_side/summary.py" "$out" > "$out/summary.txt"
