#!/usr/bin/env bash
# The navigation rows run again after the planner's bump recovery (PolicyConfig.forget_bumps) and
# the renderer's principal point (RgbdCamera.intrinsics) went into the episode code: the oracle and
# the default localizer of sims/run.py on the 50 test-split episodes (seed 1) and the 100 val ones
# (seed 0). Re-running resumes from the logs.
#   bash results/release_axis_planner/run.sh [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/../.."
workers="${1:-1}"
rows=("oracle" "fused+refine+accel+bg+travel (inv)")
python -m sims.experiments --split test --seed 1 --episodes 50 --rows "${rows[@]}" \
    --workers "$workers" --out results/release_axis_planner/test
python -m sims.experiments --split val --seed 0 --episodes 100 --rows "${rows[@]}" \
    --workers "$workers" --out results/release_axis_planner/val
