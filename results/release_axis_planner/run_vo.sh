#!/usr/bin/env bash
# The raw VOT row (`vo (inv)`: the shipped VOT's increments integrated, nothing fused) on the 100
# val episodes (seed 0) with the same code as run.sh. Re-running resumes from the log.
#   bash results/release_axis_planner/run_vo.sh [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.experiments --split val --seed 0 --episodes 100 --rows "vo (inv)" \
    --workers "${1:-1}" --out results/release_axis_planner/val_vo
