#!/usr/bin/env bash
# More rows at the code of run.sh, on the 50 test-split episodes (seed 1): the refinement inline
# (the row that lost two episodes to the planner before the bump recovery), and depth dropped with
# the compass (what fused does without depth). Re-running resumes from the log.
#   bash results/release_axis_planner/run_more.sh [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.experiments --split test --seed 1 --episodes 50 \
    --rows "fused+refine+accel (inv)" "fused+refine+accel+compass (inv) - depth" \
    --workers "${1:-1}" --out results/release_axis_planner/test_more
