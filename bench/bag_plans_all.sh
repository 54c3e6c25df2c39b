#!/usr/bin/env bash
# The view-to-plan benchmark (bench_bag_plans.py) on every recording of docs/BENCHMARKS.md,
# "Perception to plan": each bag is recorded first when out/bags lacks it (dmg-record-sim, about
# a minute each), then benchmarked; each report goes to out/bench/bag_plans/NAME.txt and its
# headline to stdout. Extra arguments go to every bench run (e.g. --no-free-space, --set ...);
# ONLY=REGEX keeps the recordings whose name matches, TAG=NAME writes to out/bench/bag_plans_NAME.
#
#   nice bash bench/bag_plans_all.sh [BENCH ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=out/bench/bag_plans${TAG:+_$TAG}
mkdir -p out/bags "$OUT"

# name | dmg-record-sim arguments | bench arguments (the same object, grasp and task)
RECORDINGS=(
  "hammer_40|--seed 7|"
  "hammer_40b|--seed 8|"
  "hammer_40c|--seed 9|"
  "hammer_40_x2|--seed 10 --grasp-x -0.02|--grasp-x -0.02"
  "hammer_40_x9|--seed 11 --grasp-x -0.09|--grasp-x -0.09"
  "box_40|--seed 13 --object gelatin_box --grasp-x 0 --roll 90 --tcp-z 0.02|--truth gelatin_box --object-class box --grasp-x 0 --roll 90 --tcp-z 0.02"
  "spoon_40|--seed 12 --object spoon|--truth spoon --object-class spoon"
)

for row in "${RECORDINGS[@]}"; do
  IFS='|' read -r name record bench <<<"$row"
  [[ "$name" =~ ${ONLY:-.} ]] || continue
  if [ ! -d "out/bags/$name" ]; then
    # shellcheck disable=SC2086
    $BIN/dmg-record-sim --out "out/bags/$name" --frames 40 $record >/dev/null
  fi
  # shellcheck disable=SC2086
  $BIN/python bench/bench_bag_plans.py --bag "out/bags/$name" $bench "$@" >"$OUT/$name.txt" 2>/dev/null
  echo "== $name: $(grep -E '^planned on' "$OUT/$name.txt"); $(grep -E '^plans valid' "$OUT/$name.txt" | sed 's/when replayed on the true [a-z_]*//'); $(grep -E '^push points' "$OUT/$name.txt" || true); $(grep -E '^completion ' "$OUT/$name.txt")"
done
