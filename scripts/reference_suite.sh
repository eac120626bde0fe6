#!/usr/bin/env bash
# Issue figures for the reference controller and its ablations: 100 seeded episodes per
# scenario (seeds 100000-100099), both robots. Writes results/reference_suite/<robot>/<policy>/.
# Usage: bash scripts/reference_suite.sh [episodes] [workers]
set -euo pipefail
episodes="${1:-100}"
workers="${2:-1}"
for robot in kuka_iiwa panda; do
  for policy in reference no_null_space no_obstacles; do
    out="results/reference_suite/${robot}/${policy}"
    video=(--no-video)
    [ "$policy" = reference ] && video=()
    nav-gym evaluate --policy "$policy" --robot "$robot" --scenario all --episodes "$episodes" \
      --workers "$workers" --out "$out" --quiet "${video[@]}"
  done
done
