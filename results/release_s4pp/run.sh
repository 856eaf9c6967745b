#!/usr/bin/env bash
# The release of vot_tiny_s4pp and its twin (results/sitting_s4pp, results/sitting_s4pp_noinv) as
# vo_model/weights/vot_tiny{,_noinv}: the records that depend on them, most-quoted first, into the
# tables' own folders (so results/regenerate.sh, run later, finds them done). Each command resumes:
# an interrupted run started again keeps the episodes it logged. After each table's priority rows
# the whole table is written again from its log (--no-run --keep-stale), so a table holds the new
# rows beside the older ones, which it lists as stale ("stale" in table.json).
#   bash results/release_s4pp/run.sh [PART...]   # parts: pairs loop test experiments compass
#                                                # (default: all)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
WORKERS=${WORKERS:-2}
parts=("$@")
(( ${#parts[@]} )) || parts=(pairs loop test experiments compass)

# shellcheck source=../experiment_rows.sh
source results/experiment_rows.sh  # rows OUT ARGS... -- ROW...

for part in "${parts[@]}"; do
  case $part in
    pairs)  # the cards' evaluations, the refinement started from the new VOT, the cards (minutes)
      bash results/regenerate.sh data evals refine cards ;;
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
    *) echo "unknown part: $part (pairs loop test experiments compass)" >&2; exit 2 ;;
  esac
done
