#!/bin/bash
# The act-latency changes of this stop, measured side by side on one machine: the code before them
# (commit 2c0090d, in its own worktree and virtual environment) and after, interleaved round by round
# in one session, then summarised (summary.py: the median over the rounds of each figure).
# OUT=folder writes a later side-by-side elsewhere (results/bench/default_test/run.sh: the default test of
# the tube-prefix layer, 3e950a7 against 6a2a806).
# usage: [OUT=folder] run.sh BEFORE_VENV BEFORE_TREE AFTER_VENV AFTER_TREE [ROUNDS]
set -e
here=$(cd "$(dirname "$0")" && pwd)
out=${OUT:-$here}
mkdir -p "$out"; out=$(cd "$out" && pwd)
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
# the solvers' and pybullet's own chatter on stdout is not a figure
sed -i '/^Polishing not needed/d; /^pybullet build time/d' "$out"/*.txt
. "$3/bin/activate"; python "$here/summary.py" "$out" > "$out/summary.txt"
