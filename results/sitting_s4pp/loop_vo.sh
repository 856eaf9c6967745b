#!/usr/bin/env bash
# The candidate as the raw VOT in the navigation loop: the `vo (inv)` row of the 100 val episodes
# (seed 0) with vot_tiny_s4pp in place of the shipped vot_tiny, at the code of
# results/release_axis_planner (whose val_vo run is the shipped model's row at the same code).
#   bash results/sitting_s4pp/loop_vo.sh [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.experiments --split val --seed 0 --episodes 100 --checkpoint results/sitting_s4pp/vot_tiny_s4pp \
    --noinv-checkpoint none --rows "vo (inv)" --workers "${1:-2}" --out results/sitting_s4pp/loop
