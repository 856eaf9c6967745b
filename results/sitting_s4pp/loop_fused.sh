#!/usr/bin/env bash
# The paper's fused row (`fused (inv)`: the VOT with the wheels and the gyro, no refinement) on the
# 100 val episodes (seed 0), for the shipped vot_tiny and for the candidate, at the same code.
#   bash results/sitting_s4pp/loop_fused.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.experiments --split val --seed 0 --episodes 100 --noinv-checkpoint none \
    --rows "fused (inv)" --workers 1 --out results/sitting_s4pp/loop_fused_shipped &
python -m sims.experiments --split val --seed 0 --episodes 100 --checkpoint results/sitting_s4pp/vot_tiny_s4pp \
    --noinv-checkpoint none --rows "fused (inv)" --workers 1 --out results/sitting_s4pp/loop_fused
wait
