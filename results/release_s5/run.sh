#!/usr/bin/env bash
# The release of vot_tiny_s5 and its twin (results/sitting_s5, results/sitting_s5_noinv) as
# vo_model/weights/vot_tiny{,_noinv}, with the loop's variance factor per alignment mode
# (sims/localization/refined.py LOOP_COV_SCALE): the records that depend on them, most-quoted
# first, into the tables' own folders (so results/regenerate.sh, run later, finds them done). Each
# table command resumes: an interrupted run started again keeps the episodes it logged; after each
# table's rows the whole table is written again from its log, listing the rows not run again as
# stale. The consistency runs rewrite their folders.
#   bash results/release_s5/run.sh [PART...]   # parts: pairs fit_depth consistency loop test
#                                              # experiments compass (default: all, in that order)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
WORKERS=${WORKERS:-2}
parts=("$@")
(( ${#parts[@]} )) || parts=(pairs fit_depth consistency loop test experiments compass)
DEFAULT_FLAGS=(--mode fused --episodes 30 --accel --refine-background --refine-travel)

# shellcheck source=../experiment_rows.sh
source results/experiment_rows.sh  # rows OUT ARGS... -- ROW...

for part in "${parts[@]}"; do
  case $part in
    pairs)  # the cards' evaluations, the refinement started from the new VOT, the cards (minutes)
      bash results/regenerate.sh data evals refine cards ;;
    fit_depth)  # the loop's factor for depth-only alignments: the default localizer, RGB dropped
      "$PY" -m sims.experiments.refine_cov_scale --split train --episodes 40 --seed 1 --workers "$WORKERS" \
        --drop rgb --scales 0.3 0.4 0.5 0.6 --out results/refine_cov_scale/train_drop_rgb.json ;;
    consistency)  # the default localizer's consistency, val and test, with both and with one dropped
      "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --workers "$WORKERS" \
        --out results/release_s5/consistency_val
      "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --split test --seed 1 --workers "$WORKERS" \
        --out results/release_s5/consistency_test
      for m in rgb depth; do
        "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --drop $m --workers "$WORKERS" \
          --out results/release_s5/consistency_val_drop_$m
        "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --drop $m --split test --seed 1 \
          --workers "$WORKERS" --out results/release_s5/consistency_test_drop_$m
      done ;;
    loop)   # the default localizer of sims/run.py, with RGB dropped, and the paper's rows
      rows results/loop_refine --episodes 100 --noinv-checkpoint none -- \
        "fused+refine+accel+bg+travel (inv)" "fused+refine+accel+bg+travel (inv) - rgb" \
        "fused+refine+accel (inv)" "fused+refine+accel (inv) - depth" "fused (inv)" ;;
    test)   # the held-out test episodes: the oracle and the default localizer
      rows results/test_split --split test --seed 1 --episodes 50 --noinv-checkpoint none -- \
        oracle "fused+refine+accel+bg+travel (inv)" "fused+refine+accel+bg+travel (inv) - rgb" ;;
    experiments)  # the modality-drop table: the oracle, then the VOT rows the issue's targets name
      rows results/experiments --episodes 100 -- \
        oracle "fused (inv)" "vo (inv)" "fused (inv) - rgb" "fused (inv) - depth" \
        "fused (noinv)" "vo (noinv)" "fused (noinv) - depth" "fused+refine+accel (inv)" ;;
    compass)  # depth dropped, the heading from the Manhattan-world compass: val and test
      rows results/loop_refine --episodes 100 --noinv-checkpoint none -- \
        "fused+refine+accel+compass (inv) - depth"
      rows results/test_split --split test --seed 1 --episodes 50 --noinv-checkpoint none -- \
        "fused+refine+accel+compass (inv) - depth" ;;
    *) echo "unknown part: $part (pairs fit_depth consistency loop test experiments compass)" >&2; exit 2 ;;
  esac
done
