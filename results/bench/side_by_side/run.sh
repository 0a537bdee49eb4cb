#!/bin/bash
# The act-latency changes of this stop, measured side by side on one machine: the code before them
# (commit 2c0090d, in its own worktree and virtual environment) and after, interleaved round by round
# in one session, then summarised (summary.py: the median over the rounds of each figure).
# usage: run.sh BEFORE_VENV BEFORE_TREE AFTER_VENV AFTER_TREE [ROUNDS]
set -e
out=$(cd "$(dirname "$0")" && pwd)
rounds=${5:-4}
run() {  # venv tree label config seeds extra...
  . "$1/bin/activate"; (cd "$2" && rkmpc-bench bench "$4" --seeds "$5" --no-baseline --no-progress "${@:6}" \
      -o "$out/$3.csv" > "$out/$3.txt" 2>&1); deactivate
}
for round in $(seq 1 "$rounds"); do
  run "$1" "$2" "before_duffing_$round" duffing_paper 3
  run "$3" "$4" "after_duffing_$round" duffing_paper 3
done
for round in 1 2; do
  run "$1" "$2" "before_quadrotor_$round" quadrotor_waypoint_more_data 2 --controllers rkmpc
  run "$3" "$4" "after_quadrotor_$round" quadrotor_waypoint_more_data 2 --controllers rkmpc
done
. "$3/bin/activate"; python "$out/summary.py" "$out" > "$out/summary.txt"
