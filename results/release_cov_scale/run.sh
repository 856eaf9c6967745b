#!/usr/bin/env bash
# The records that LOOP_COV_SCALE (sims/localization/refined.py, results/refine_cov_scale) changes,
# most-quoted first: the default localizer's consistency on val and test (the issue's loop target),
# then every navigation row that runs the refinement, into the tables' own folders (so
# results/regenerate.sh, run later, finds them done). Rows without the refinement (the paper's
# vo / fused rows, the oracle) do not run it and are left for regenerate.sh: their episodes do
# not depend on the factor, but the episode-code fingerprint lists them as stale. Each table
# command resumes; the consistency runs rewrite their folders.
#   bash results/release_cov_scale/run.sh [PART...]   # parts: consistency loop test experiments
#                                                     # consistency_table loop_rest test_rest
#                                                     # consistency_drop (default: the first five)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
WORKERS=${WORKERS:-2}
parts=("$@")
(( ${#parts[@]} )) || parts=(consistency loop test experiments consistency_table)
DEFAULT_FLAGS=(--mode fused --episodes 30 --accel --refine-background --refine-travel)

# shellcheck source=../experiment_rows.sh
source results/experiment_rows.sh  # rows OUT ARGS... -- ROW...

for part in "${parts[@]}"; do
  case $part in
    consistency)  # the default localizer of sims/run.py: val (the consistency table's episodes), test
      "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --workers "$WORKERS" \
        --out results/release_cov_scale/consistency_val
      "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --split test --seed 1 --workers "$WORKERS" \
        --out results/release_cov_scale/consistency_test ;;
    consistency_drop)  # the same with one modality dropped (depth alone; RGB alone, with the compass)
      for m in rgb depth; do
        "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --drop $m --workers "$WORKERS" \
          --out results/release_cov_scale/consistency_val_drop_$m
        "$PY" -m sims.experiments.consistency "${DEFAULT_FLAGS[@]}" --drop $m --split test --seed 1 \
          --workers "$WORKERS" --out results/release_cov_scale/consistency_test_drop_$m
      done ;;
    loop)  # the default localizer, RGB dropped, and the refined rows the README quotes
      rows results/loop_refine --episodes 100 --noinv-checkpoint none -- \
        "fused+refine+accel+bg+travel (inv)" "fused+refine+accel+bg+travel (inv) - rgb" \
        "fused+refine+accel (inv)" "fused+refine+accel (inv) - depth" \
        "fused+refine+accel+compass (inv) - depth" ;;
    test)
      rows results/test_split --split test --seed 1 --episodes 50 --noinv-checkpoint none -- \
        "fused+refine+accel+bg+travel (inv)" "fused+refine+accel+bg+travel (inv) - rgb" \
        "fused+refine+accel+compass (inv) - depth" ;;
    experiments)  # the modality-drop table's one refined row
      rows results/experiments --episodes 100 -- "fused+refine+accel (inv)" ;;
    consistency_table)  # results/consistency and README's consistency block (regenerate.sh step 11)
      bash results/regenerate.sh consistency ;;
    loop_rest)  # the refined loop table's other rows (regenerate.sh step 9 resumes with them)
      bash results/regenerate.sh loop_refine ;;
    test_rest)
      bash results/regenerate.sh test_split ;;
    *) echo "unknown part: $part (consistency loop test experiments consistency_table loop_rest test_rest" \
            "consistency_drop)" >&2
       exit 2 ;;
  esac
done
