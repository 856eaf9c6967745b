#!/usr/bin/env bash
# The candidate in the navigation loop on the 100 val episodes (seed 0), at the code of this
# release (episode fingerprint in every record): the raw VOT (`vo (inv)`) and the paper's fused
# row (`fused (inv)`: the VOT with the wheels and the gyro, no refinement). The shipped model's
# rows at the same code: results/experiments ("vo (inv)") and results/loop_refine ("fused (inv)").
#   bash results/sitting_s5/loop.sh [WORKERS]
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.experiments --split val --seed 0 --episodes 100 --checkpoint results/sitting_s5/vot_tiny_s5 \
    --noinv-checkpoint none --rows "vo (inv)" "fused (inv)" --workers "${1:-2}" --out results/sitting_s5/loop
