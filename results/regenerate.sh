#!/usr/bin/env bash
# Regenerate every record under results/ and every model card in vo_model/weights that depends on
# the shipped VOT checkpoints (vo_model/weights/vot_tiny{,_noinv,_noact,_depth,_rgb}), with the
# commands and options that produced the current records. Run it after a release has put new
# checkpoints under the shipped names (the last release did this by hand, commits
# cc926af..c71c0d0).
#
#   bash results/regenerate.sh --list               # the numbered steps
#   bash results/regenerate.sh --dry-run [STEP...]  # print the commands, run nothing
#   bash results/regenerate.sh [STEP...]            # run the named steps (default: every step
#                                                   # not marked opt-in), in the numbered order
#
# A STEP is its number or its name. Each step logs to runs/logs/regenerate_<name>.log (runs/ is
# git-ignored); the first failure stops the script. The experiment tables use the resumable form
# of `python -m sims.experiments` (--rerun-stale --order rows, same --out): an interrupted step
# started again keeps the rows it finished and runs only the episodes still stale or missing.
# Bash reads a script as it runs it: editing this file while a step runs breaks the run.
#
# Environment: PYTHON (default python), WORKERS (episode workers, default 2; no record depends on
# it: "Results do not depend on it", python -m sims.experiments --help), REFINE_VAL_DATA and
# REFINE_TEST_DATA (the refinement's 600-pair sets at 341x192, see below).
#
# Not regenerated here (each checked; why):
# - results/compass/: python -m vo_model.evaluate_compass reads single RGB frames
#   (vo_model.manhattan); no VOT.
# - results/accel_calibration/, results/refine_cov_scale/ and results/refine_floors/: these DO run the shipped VOT
#   (fused+refine episodes on train: sims/experiments/accel_calibration.py line 68,
#   sims/experiments/refine_floors.py and refine_cov_scale.py via run_fit_episodes), but they are
#   the fits behind code constants (sims/localization/wheel_imu.py ACCEL_CALIBRATION;
#   sims/localization/refined.py LOOP_COV_FLOORS, DEPTH_FIT_FLOORS, LOOP_COV_SCALE) and the last
#   release kept them (but for LOOP_COV_SCALE, fitted after it), as it kept results/refine's
#   train files (results/refine/README.md, last paragraph). Steps 2 and 3 below rerun them, opt-in
#   only: a release that refits must also decide whether to update those constants, which changes
#   the episode-code fingerprint and makes every episode record stale (the non-VOT rows oracle,
#   blind, wheel_imu, wheel_imu+accel included), so do it before every navigation step.
# - results/refine/train_*.json: the covariance factors and the restarts' and travel rules were
#   fitted and decided on them, with the first release's start, by earlier code (some with --set
#   overrides); results/refine/README.md keeps them "as they were". Not reproducible by the
#   current code, and not in any card.
# - results/mirror_ab/ except eval_released_*_val.json: the --mirror all/turns A/B of the first
#   release's vot_tiny (eval_{shipped,all,turns}_*, eval_*_turns_test.json, log_*.csv) and
#   mirror_ab/loop (the A/B's loop rows with vot_tiny_turns; rerunning its command now, which names
#   vo_model/weights/vot_tiny, would put the new release in the A/B's "turns" column).
# - results/long_ft/: the candidates' own records (runs/vot_tiny*_long/best, copied there), their
#   cards and loop/; eval_released_test.json is the comparison against the release of its time.
#   When the candidates become the shipped checkpoints, step 6 writes their cards in
#   vo_model/weights.
# - results/release_axis_planner/, results/planner_recovery/, results/resize_gap/,
#   results/intrinsics_axis/, results/mirror_tta/, results/sitting_s4pp/ (but for the copy of its
#   checkpoint that is now vo_model/weights/vot_tiny) and results/sitting_s4pp_noinv/: each is a
#   comparison of its time (before/after a code change, or a candidate against the release it was
#   measured beside); rerunning it with the current checkpoints would compare a release with
#   itself. results/release_s4pp/run.sh ran this release's most-quoted rows first (into the tables
#   below, so the steps here find them done) and summary.py prints its table.
# - README figures that come from no command of this script and are typed by hand: the VO table
#   and its prose ("The VO model"), "The mirror and the robot's drift", the refinement table
#   ("Geometric refinement"), the loop_refine and test-split tables (with the first release's
#   columns), the accelerometer's loop table, the prose around every table, and the imu_odometry
#   table's "VOT (rgb+depth, card)" column; the
#   benchmarks (bench_vo.py, bench_episode.py) time the shipped VOT but write no record. The run
#   prints this list again at the end. tests/vo_model/test_shipped_outputs.py and test_shipped.py
#   are part of a release itself: no step writes them.

set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python}
WORKERS=${WORKERS:-2}

# The 4 000 held-out val pairs the cards are evaluated on (results/mirror_ab/README.md line 9).
VAL_DATA=data/vo_val
# The refinement's pair sets: 600 pairs a split at 341x192, "python -m sims.collect --split SPLIT
# --samples 600 --size 341x192" (results/refine/README.md line 2).
# UNKNOWN: the directories the current results/refine records were read from are recorded nowhere
# (the only name in the repository is evaluate_refine's --help example, data/vo_val_full). A
# collection is a pure function of its command ("recollected val pairs reproduce the card's
# figures exactly", commit ea6a6a9), so step 1 collects them here if they are missing; point
# these at existing collections to reuse them.
REFINE_VAL_DATA=${REFINE_VAL_DATA:-data/vo_val_341x192}
REFINE_TEST_DATA=${REFINE_TEST_DATA:-data/vo_test_341x192}

# ---------------------------------------------------------------------------------------------
# Model-card text (python -m vo_model.card --note / --compare): the "## Training" bullets after the
# five standard lines (data, epochs, initialised from, training time, modality subsets) and the
# "## For comparison:" headings. They describe the release of results/long_ft (each checkpoint:
# its first release, the 2-epoch --mirror turns fine-tune on vo_train_s2, then 5 epochs on
# vo_train_s3). A later release must rewrite the lineage lines and check the measured ones
# (marked MEASURED) against its evaluations.
# ---------------------------------------------------------------------------------------------
NOTES_vot_tiny=(
  "lineage: the first release (7 epochs, 4 375 steps of batch 64, lr 2e-4, 70.3 min on one thread, 40 000 train pairs, every action mirrored: python -m vo_model.train --data data/vo_train --val-data data/vo_val --out runs/vot_tiny --config tiny --mirror all --epochs 7 --batch-size 64 --lr 2e-4 --time-budget 75 --seed 0), a 2-epoch fine-tune on 60 000 new pairs (vo_train_s2, 1 874 steps, lr 1e-4, 28.2 min on one thread, only the turns mirrored), 5 epochs on 150 000 new pairs (vo_train_s3, 11 715 steps, 83 min on both cores, results/long_ft), 2 epochs on 200 000 new pairs (vo_train_s4, 6 250 steps, 85 min on both cores, results/sitting_s4pp), then the sitting above: 650 000 pairs and about 5.3 hours of CPU in all"
  "data of the last sitting: python -m sims.collect --split train --seed 5 --samples 200000 --size 80x40 --workers 2 --compression lzf (200 000 new pairs from train scenes, vo_train_s5); validation and evaluation: the 4 000 val pairs (--split val --samples 4000)"
  "command of the last sitting: python -m vo_model.train --init results/sitting_s4pp/vot_tiny_s4pp --data data/vo_train_s5 --val-data data/vo_val --out runs/vot_tiny_s5 --epochs 2 --batch-size 64 --lr 1e-4 --time-budget 88 --threads 2 --seed 5 --mirror turns --mirror-axis principal_point (both cores, 46.5 min; results/sitting_s5; the start is byte for byte the vot_tiny of the previous release)"
  # MEASURED
  "what limited it: the mean of dx, dy (val FORWARD / LEFT / RIGHT 1.41 / 1.14 / 1.09 cm) stays short of the 1 cm target (the heading, 0.33-0.38 deg, is under 0.4), and RGB alone is at 0.89x the prior's FORWARD translation (0.6x); the validation loss still fell in the last epoch, and each sitting of 200 000 new pairs bought about 5 %. More data and steps, a larger frame size and a GPU are the levers"
  # MEASURED
  "bias: with RGB + depth, FORWARD's mean signed error is within 0.02 cm and 0.01 deg of zero on val, the turns' dx within 0.06 cm (dy +0.18 / +0.06 cm LEFT / RIGHT) since the last two sittings mirrored them about the principal point (the 'bias' column)"
)
COMPARE_vot_tiny_noinv="the same model trained without modality invariance (always RGB + depth; vot_tiny_noinv: the same lineage, every sitting with --modality-probs rgb+depth:1, the last two in results/sitting_s4pp_noinv and results/sitting_s5_noinv)"

NOTES_vot_tiny_noact=(
  "lineage: the first release (vot_tiny's first recipe and steps, 102.3 min on one thread, with --set action_input=false prealign=false), the 2-epoch fine-tune on vo_train_s2 (27.5 min on one thread), then the sitting above"
  "data of the last sitting: python -m sims.collect --split train --seed 3 --samples 150000 --size 80x40 --workers 2 --compression lzf (150 000 new pairs from train scenes, vo_train_s3, 6.2 min); validation and evaluation: the 4 000 val pairs (--split val --samples 4000)"
  "command of the last sitting: python -m vo_model.train --init vo_model/weights/vot_tiny_noact --data data/vo_train_s3 --val-data data/vo_val --out runs/vot_tiny_noact_long --epochs 5 --batch-size 64 --lr 1e-4 --threads 2 --seed 3 --mirror turns (both cores; results/long_ft)"
  "purpose: the paper's Table 1, the VOT without the action token; here the model never sees the action: no action token, one target mean and std for all actions, no pre-warp by the action's motion. Same data, recipe, modality invariance and steps as vot_tiny"
  "its 'prior' column is the mean of all increments (the model has no action); the action prior is in vot_tiny's card"
)
COMPARE_noact="vot_tiny (with the action; two sittings more than this model: results/sitting_s4pp and results/sitting_s5) on the same pairs"

NOTES_vot_tiny_depth=(
  "lineage: the first release (vot_tiny's first recipe and steps, 79.2 min on one thread, with --set modalities=depth --modality-probs depth:1.0), the 2-epoch fine-tune on vo_train_s2 (19.5 min on one thread), then the sitting above, in two parts (stopped by --time-budget 46 at step 8 849, then --resume)"
  "data of the last sitting: python -m sims.collect --split train --seed 3 --samples 150000 --size 80x40 --workers 2 --compression lzf (150 000 new pairs from train scenes, vo_train_s3, 6.2 min); validation and evaluation: the 4 000 val pairs (--split val --samples 4000)"
  "command of the last sitting: python -m vo_model.train --init vo_model/weights/vot_tiny_depth --data data/vo_train_s3 --val-data data/vo_val --out runs/vot_tiny_depth_long --epochs 5 --batch-size 64 --lr 1e-4 --threads 2 --seed 3 --mirror turns --modality-probs depth:1 (both cores; results/long_ft)"
  "purpose: the paper's Table 2, a VOT trained on depth alone against the invariant vot_tiny fed depth only; same data, recipe and steps as vot_tiny"
)
COMPARE_depth="vot_tiny (invariant; two sittings more than this model: results/sitting_s4pp and results/sitting_s5) on the same pairs"

NOTES_vot_tiny_rgb=(
  "lineage: the first release (vot_tiny's first recipe and steps, 81.3 min on one thread, with --set modalities=rgb --modality-probs rgb:1.0), the 2-epoch fine-tune on vo_train_s2 (19.6 min on one thread), then the sitting above"
  "data of the last sitting: python -m sims.collect --split train --seed 3 --samples 150000 --size 80x40 --workers 2 --compression lzf (150 000 new pairs from train scenes, vo_train_s3, 6.2 min); validation and evaluation: the 4 000 val pairs (--split val --samples 4000)"
  "command of the last sitting: python -m vo_model.train --init vo_model/weights/vot_tiny_rgb --data data/vo_train_s3 --val-data data/vo_val --out runs/vot_tiny_rgb_long --epochs 5 --batch-size 64 --lr 1e-4 --threads 2 --seed 3 --mirror turns --modality-probs rgb:1 (both cores; results/long_ft)"
  "purpose: the paper's Table 2, a VOT trained on rgb alone against the invariant vot_tiny fed rgb only; same data, recipe and steps as vot_tiny"
)
COMPARE_rgb="vot_tiny (invariant; two sittings more than this model: results/sitting_s4pp and results/sitting_s5) on the same pairs"

# ---------------------------------------------------------------------------------------------
# Rows of the experiment tables, in each table's order.
# ---------------------------------------------------------------------------------------------
# results/experiments: its 21 VOT rows (table.json "rows"; README "The modality-drop experiment"),
# the rows README and sims/run.py quote most first (a sitting cut short has those), then its four
# rows without a VOT (oracle, blind, wheel_imu, wheel_imu+accel): --rerun-stale runs them only when
# the episode code changed since their records (a release that changed it makes them stale too).
# The table's row order is sims.experiments' own, whatever the order here.
EXPERIMENT_ROWS=(
  "fused+refine+accel (inv)" "vo (inv)" "fused (inv)" "fused+accel (inv)"
  "fused (inv) - rgb" "fused (inv) - depth" "vo (inv) - rgb" "vo (inv) - depth"
  "vo (noinv)" "fused (noinv)" "vo (noinv) - rgb" "vo (noinv) - depth"
  "fused (noinv) - rgb" "fused (noinv) - depth"
  "vo (inv) - depth+rgb"
  "vo (noact)" "fused (noact)" "vo (depth)" "fused (depth)" "vo (rgb)" "fused (rgb)"
  oracle blind wheel_imu "wheel_imu+accel"
)
# results/loop_refine: README.md line 978 (and results/loop_refine/table.json "rows").
LOOP_REFINE_ROWS=(
  "fused (inv)" "fused+refine (inv)" "fused+refine+rgbalign (inv) - depth" "fused+refine (inv) - rgb"
  "fused+refine+depthfit (inv)" "fused+refine+accel (inv)" "fused+refine+accel (inv) - rgb"
  "fused+refine+accel (inv) - depth" "fused+refine+rgbalign+accel (inv) - depth"
  "fused+refine+accel+depthfit (inv)" "fused+refine+accel+compass (inv)"
  "fused+refine+accel+compass (inv) - depth" "fused+refine+accel+bg (inv)"
  "fused+refine+accel+bg (inv) - rgb" "fused+refine+accel+bg+travel (inv)"
  "fused+refine+accel+bg+travel (inv) - rgb"
)
# results/test_split: README.md lines 1327-1331 (and results/test_split/table.json "rows").
TEST_SPLIT_ROWS=(
  oracle "fused (inv)" "fused+accel (inv)" "fused+refine+accel (inv)" "fused+refine+accel+depthfit (inv)"
  "fused+refine+accel (inv) - rgb" "fused+refine+accel (inv) - depth"
  "fused+refine+rgbalign+accel (inv) - depth" "fused+refine+accel+compass (inv)"
  "fused+refine+accel+compass (inv) - depth" "fused+refine+accel+bg (inv)"
  "fused+refine+accel+bg (inv) - rgb" "fused+refine+accel+bg+travel (inv)"
  "fused+refine+accel+bg+travel (inv) - rgb"
)
# results/consistency: folder and flags per row, in the README table's order. The flags follow
# from each consistency.json's "localization" label (sims/experiments/consistency.py builds it
# from --no-refine, --accel, --refine-floors, --refine-background, --refine-travel).
CONSISTENCY_RUNS=(
  "fused|--no-refine"
  "fused_accel|--no-refine --accel"
  "fused_refine|"
  "fused_refine_accel|--accel"
  "fused_refine_floors|--refine-floors global"
  "fused_refine_accel_floors|--accel --refine-floors global"
  "fused_refine_depthfit|--refine-floors depth_fit"
  "fused_refine_accel_depthfit|--accel --refine-floors depth_fit"
  "fused_refine_accel_bg|--accel --refine-background"
  "fused_refine_accel_bg_travel|--accel --refine-background --refine-travel"
)

# The five shipped checkpoints and the modality subsets each is evaluated on (every subset it
# takes, vot_tiny also none: results/mirror_ab/README.md, "The released checkpoints'
# evaluations"; the subsets and their order as in the current eval_released_*_val.json files).
CHECKPOINTS=(vot_tiny vot_tiny_noinv vot_tiny_noact vot_tiny_depth vot_tiny_rgb)
declare -A SUBSETS=(
  [vot_tiny]="rgb depth rgb,depth none"
  [vot_tiny_noinv]="rgb depth rgb,depth"
  [vot_tiny_noact]="rgb depth rgb,depth"
  [vot_tiny_depth]="depth"
  [vot_tiny_rgb]="rgb"
)

# ---------------------------------------------------------------------------------------------
DRY_RUN=0

quote() {  # print the arguments as a shell command line that can be pasted back
  local out="" a
  for a in "$@"; do
    if [[ $a =~ ^[A-Za-z0-9_./:=,+@%-]+$ ]]; then
      out+="$a "
    else
      out+="'${a//\'/\'\\\'\'}' "
    fi
  done
  printf '%s\n' "${out% }"
}

run() {  # run a command, or print it with --dry-run
  if (( DRY_RUN )); then
    quote "$@"
  else
    printf '+ %s\n' "$(quote "$@")"
    "$@"
  fi
}

experiments() {  # python -m sims.experiments, resumable: stale episodes run again, row by row
  run "$PY" -m sims.experiments "$@" --workers "$WORKERS" --rerun-stale --order rows
}

# ---------------------------------------------------------------------------------------------
# The steps, in priority order: the inputs first (data), then the pair-level records and the
# cards (minutes), then the navigation records (hours): the modality-drop table and the claims
# built on it, then the refined loop, the test split and the consistency table.
# STEPS: name|opt-in (1) or default (0)|what it regenerates (rough duration where a README or
# commit states one)
# ---------------------------------------------------------------------------------------------
STEPS=(
  "data|0|prerequisite collections, only what is missing or unfinished: data/vo_val (4 000 val pairs at 80x40) and the refinement's 600 val / 600 test pairs at 341x192 (README 'Collecting VO training data': 44 000 pairs at 80x40 took 5.5 min with 2 workers)"
  "accel_calibration|1|[opt-in] results/accel_calibration/train.json: the accelerometer scale fit on 40 train episodes of fused+refine+accel (duration not stated)"
  "refine_floors|1|[opt-in] results/refine_cov_scale/train{,_low}.json: the loop's variance factor on the refinement's covariance, 9 factors x 40 train episodes in two runs (train.json, train_low.json; about 3 min a factor on 2 workers); results/refine_floors/{rgbd,rgbd_depth_fit,depth,rgb}.json: the loop floors fitted on 40 train episodes per alignment mode (duration not stated)"
  "evals|0|results/mirror_ab/eval_released_<name>_val.json for the five checkpoints (the cards' --eval; 1.5 min for the five on 2 cores in the last release's run)"
  "refine|0|results/refine/{val,test}_341x192{,_at_170x96}{,_wheels}.json: the refinement started from vot_tiny on 600 pairs a split (9.4 min for the eight in the last release's run, 2 cores)"
  "cards|0|vo_model/weights/MODEL_CARD.md and MODEL_CARD_vot_tiny_{noact,depth,rgb}.md from steps 4-5 (formatting only: seconds)"
  "experiments|0|results/experiments: the 21 VOT rows of the modality-drop table x 100 val episodes (and its 4 rows without a VOT where the episode code changed), then the whole table and README's experiment block (hours: the previous release's run did 14 of its 25 rows, 1 400 episodes, in 1 h 54 min with 2 workers; the current release's last part, 888 episodes of 9 rows, 1 h 6 min; rows whose episodes fail run 500 steps an episode and take 14-18 min each)"
  "claims|0|results/claims/eval_<name>.json (copies of step 4's evaluations), results/claims/claims.md and README's claims block, from results/experiments/table.json and those copies (formatting only: seconds)"
  "loop_refine|0|results/loop_refine: 16 refined-loop rows x 100 val episodes (1 h 13 min on 2 workers in the current release's run)"
  "test_split|0|results/test_split: 14 rows x 50 test episodes, seed 1 (31 min on 2 workers in the current release's run)"
  "consistency|0|results/consistency/*: 10 localizations x 30 val episodes, then README's consistency block (16 min on 2 workers in the current release's run)"
)

# 1. Prerequisite data ("Collecting VO training data"; results/mirror_ab/README.md line 9 and
#    results/refine/README.md line 2). A collection whose manifest says it is complete is kept as
#    it is (whatever its --compression); otherwise sims.collect resumes it ("Re-running the same
#    command resumes", python -m sims.collect --help). data/vo_test (80x40) is not needed: no
#    record regenerated here evaluates on it.
collect() {  # collect OUT ARGS...: run python -m sims.collect unless OUT is complete
  local out=$1; shift
  if [[ -f $out/manifest.json ]] && grep -q '"complete": true' "$out/manifest.json"; then
    printf '# %s is complete: kept\n' "$out"
  else
    run "$PY" -m sims.collect "$@" --out "$out"
  fi
}

step_data() {
  collect "$VAL_DATA" --split val --samples 4000 --size 80x40 --workers 2 --compression lzf
  # --compression is not given in results/refine/README.md (the default, gzip); it changes the
  # files, not the pairs.
  collect "$REFINE_VAL_DATA" --split val --samples 600 --size 341x192 --workers 2
  collect "$REFINE_TEST_DATA" --split test --samples 600 --size 341x192 --workers 2
}

# 2. [opt-in] README "The accelerometer" (line 276) and the comment on ACCEL_CALIBRATION in
#    sims/localization/wheel_imu.py (lines 31-38). The fit is printed as an ACCEL_CALIBRATION line;
#    updating the constant is the release's decision (see the header).
#    UNKNOWN: its --out (the record is results/accel_calibration/train.json; no command names it).
step_accel_calibration() {
  run "$PY" -m sims.experiments.accel_calibration --split train --episodes 40 --seed 1 --workers 2 \
    --out results/accel_calibration/train.json
}

# 3. [opt-in] README "Fused with the geometric refinement" (python -m sims.experiments.refine_floors,
#    results/refine_floors/; python -m sims.experiments.refine_cov_scale, results/refine_cov_scale/)
#    and the comments on LOOP_COV_FLOORS / LOOP_COV_SCALE / DEPTH_FIT_FLOORS in
#    sims/localization/refined.py. The current code writes the global floors
#    and the depth-fit ones into one JSON, so rgbd.json (written before the depth-fit split,
#    commit 36b9517) and rgbd_depth_fit.json (commit 816c339) come from one run now.
#    UNKNOWN: their --out (no command names the files).
step_refine_floors() {
  # The loop's variance factor first (sims/localization/refined.py LOOP_COV_SCALE): the floors are
  # fitted against the covariance that factor gives. Two runs, as the record was made (the first
  # grid's best, 0.3, was its smallest factor, so the smaller ones ran after it); together they
  # are the command's default grid.
  run "$PY" -m sims.experiments.refine_cov_scale --split train --episodes 40 --seed 1 --workers 2 \
    --scales 0.3 0.4 0.5 0.6 0.7 1.0 --out results/refine_cov_scale/train.json
  run "$PY" -m sims.experiments.refine_cov_scale --split train --episodes 40 --seed 1 --workers 2 \
    --scales 0.15 0.2 0.25 --out results/refine_cov_scale/train_low.json
  run "$PY" -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2 \
    --out results/refine_floors/rgbd_depth_fit.json
  run cp results/refine_floors/rgbd_depth_fit.json results/refine_floors/rgbd.json
  run "$PY" -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2 --drop rgb \
    --out results/refine_floors/depth.json
  run "$PY" -m sims.experiments.refine_floors --split train --episodes 40 --seed 1 --workers 2 --drop depth \
    --out results/refine_floors/rgb.json
}

# 4. The val evaluations the cards are written from and "The paper's claims" reads (README line
#    1378; results/mirror_ab/README.md, "The released checkpoints' evaluations"; commits 185e280
#    and c68f2fd). Step 8 copies them to results/claims/eval_<name>.json (byte-identical) when
#    it writes the claims from them, so that results/claims stays one release's until the
#    experiment rows it reads have run again. The README's VO table ("The VO model") and the
#    long_ft comparisons quote these files.
#    UNKNOWN: --threads of the current files (not recorded; the command in results/mirror_ab/README.md
#    lines 110-111 gives none, so none is given here).
step_evals() {
  local name
  for name in "${CHECKPOINTS[@]}"; do
    # shellcheck disable=SC2086  # the subsets are separate words
    run "$PY" -m vo_model.evaluate --checkpoint "vo_model/weights/$name" --data "$VAL_DATA" \
      --modalities ${SUBSETS[$name]} --json "results/mirror_ab/eval_released_${name}_val.json"
  done
}

# 5. README "Geometric refinement of the VO step" (its table) and the refinement sections of
#    MODEL_CARD.md; results/refine/README.md (lines 1-3, 22-29: one run per file, the RGB-only
#    entries from the same run; the _wheels files with --wheels, RGB-D and depth only); commit
#    9046ddf. The start is the shipped VOT (evaluate_refine's default --checkpoint).
step_refine() {
  local split data
  for split in val test; do
    if [[ $split == val ]]; then data=$REFINE_VAL_DATA; else data=$REFINE_TEST_DATA; fi
    run "$PY" -m vo_model.evaluate_refine --data "$data" --json "results/refine/${split}_341x192.json"
    run "$PY" -m vo_model.evaluate_refine --data "$data" --modes rgbd,depth --wheels \
      --json "results/refine/${split}_341x192_wheels.json"
    run "$PY" -m vo_model.evaluate_refine --data "$data" --size 170x96 \
      --json "results/refine/${split}_341x192_at_170x96.json"
    run "$PY" -m vo_model.evaluate_refine --data "$data" --size 170x96 --modes rgbd,depth --wheels \
      --json "results/refine/${split}_341x192_at_170x96_wheels.json"
  done
}

# 6. The model cards (README "The VO model" and "The paper's claims" point to them), written by
#    python -m vo_model.card only (commit 9046ddf). --refine and --compare names are the cards'
#    section headings; their order is the cards' section order. No card exists for vot_tiny_noinv:
#    its evaluation is vot_tiny's comparison section.
step_cards() {
  local ev=results/mirror_ab rf=results/refine note args
  args=()
  for note in "${NOTES_vot_tiny[@]}"; do args+=(--note "$note"); done
  run "$PY" -m vo_model.card --checkpoint vo_model/weights/vot_tiny --eval "$ev/eval_released_vot_tiny_val.json" \
    --refine \
      "val scenes, 600 pairs at 341x192=$rf/val_341x192.json" \
      "val scenes, 600 pairs at 341x192, with the wheels' travel on FORWARD pairs without a collision (RGB-D and depth only)=$rf/val_341x192_wheels.json" \
      "test scenes, 600 pairs at 341x192=$rf/test_341x192.json" \
      "test scenes, 600 pairs at 341x192, with the wheels' travel on FORWARD pairs without a collision (RGB-D and depth only)=$rf/test_341x192_wheels.json" \
      "val scenes, aligned at 170x96 (the loop's size)=$rf/val_341x192_at_170x96.json" \
      "val scenes, aligned at 170x96, with the wheels' travel (RGB-D and depth only)=$rf/val_341x192_at_170x96_wheels.json" \
      "test scenes, aligned at 170x96 (the loop's size)=$rf/test_341x192_at_170x96.json" \
      "test scenes, aligned at 170x96, with the wheels' travel (RGB-D and depth only)=$rf/test_341x192_at_170x96_wheels.json" \
    --compare "$COMPARE_vot_tiny_noinv=$ev/eval_released_vot_tiny_noinv_val.json" \
    "${args[@]}" --out vo_model/weights/MODEL_CARD.md

  ablation_card vot_tiny_noact "$COMPARE_noact"
  ablation_card vot_tiny_depth "$COMPARE_depth"
  ablation_card vot_tiny_rgb "$COMPARE_rgb"
}

# An ablation's card: its evaluation, vot_tiny's on the same pairs for comparison, its notes.
ablation_card() {
  local name=$1 heading=$2 ev=results/mirror_ab note args=()
  local -n notes="NOTES_$name"
  for note in "${notes[@]}"; do args+=(--note "$note"); done
  run "$PY" -m vo_model.card --checkpoint "vo_model/weights/$name" --eval "$ev/eval_released_${name}_val.json" \
    --compare "$heading=$ev/eval_released_vot_tiny_val.json" \
    "${args[@]}" --out "vo_model/weights/MODEL_CARD_$name.md"
}

# 7. README "The modality-drop experiment" (the block between the experiment markers, README line
#    778: --episodes 100 --workers 2 --readme README.md; val, seed 0, the defaults, as table.json
#    "settings"); commits ef85809, c68f2fd, e8665ed (--order rows). Its 25 rows (a run with --rows
#    writes a table of those rows alone), then the whole table from the log without running
#    anything.
step_experiments() {
  experiments --episodes 100 --rows "${EXPERIMENT_ROWS[@]}" --out results/experiments
  run "$PY" -m sims.experiments --episodes 100 --no-run --out results/experiments --readme README.md
}

# 8. README "The paper's claims" (the block between the claims markers): the command of
#    sims/experiments/claims.py's docstring (lines 4-7) with the files results/claims holds
#    (vot_tiny_noinv's copy is not an input: the claims use inv, noact, depth, rgb); commit c68f2fd.
step_claims() {
  local name
  for name in "${CHECKPOINTS[@]}"; do
    run cp "results/mirror_ab/eval_released_${name}_val.json" "results/claims/eval_${name}.json"
  done
  run "$PY" -m sims.experiments.claims --table results/experiments/table.json \
    --eval inv=results/claims/eval_vot_tiny.json noact=results/claims/eval_vot_tiny_noact.json \
           depth=results/claims/eval_vot_tiny_depth.json rgb=results/claims/eval_vot_tiny_rgb.json \
    --out results/claims --readme README.md
}

# 9. README "Fused with the geometric refinement" (its 16-row table, and the loop rows quoted in
#    "The accelerometer", "The refinement in the background" and "The Manhattan-world compass"):
#    README line 978; commits af0cf04, c71c0d0. UNKNOWN: the workers of the current records (the
#    README command gives none, i.e. 1); WORKERS is used, which changes no result.
step_loop_refine() {
  experiments --episodes 100 --noinv-checkpoint none --rows "${LOOP_REFINE_ROWS[@]}" --out results/loop_refine
}

# 10. README "On test-split scenes" (its table, and the test figures of "The refinement in the
#     background" and "The Manhattan-world compass"): README lines 1327-1331; commit 82c5ca4.
step_test_split() {
  experiments --split test --seed 1 --episodes 50 --noinv-checkpoint none --rows "${TEST_SPLIT_ROWS[@]}" \
    --out results/test_split
}

# 11. README "Fused with the geometric refinement", the consistency table (the block between the
#     consistency markers) and its prose: python -m sims.experiments.consistency --mode fused
#     --episodes 30 (README line 1084; val, seed 0, ekf: each consistency.json); commits af0cf04
#     (the +bg rows), a6abe7e (the other eight). Not resumable: each run rewrites its folder.
#     UNKNOWN: the workers of the current records (not recorded; results are in episode order and
#     do not depend on it) and the exact --tabulate command (the table is written by --tabulate
#     --readme, sims/experiments/consistency.py; its row order here is the current table's).
step_consistency() {
  local entry dir flags jsons=()
  for entry in "${CONSISTENCY_RUNS[@]}"; do
    dir=${entry%%|*}
    flags=${entry#*|}
    # shellcheck disable=SC2086  # the flags are separate words
    run "$PY" -m sims.experiments.consistency --mode fused --episodes 30 $flags --workers "$WORKERS" \
      --out "results/consistency/$dir"
    jsons+=("results/consistency/$dir/consistency.json")
  done
  run "$PY" -m sims.experiments.consistency --tabulate "${jsons[@]}" --readme README.md
}

# ---------------------------------------------------------------------------------------------
README_BY_HAND="README sections to update by hand after the run (no command writes them): \
'The VO model' (the VO table and its prose, from results/mirror_ab/eval_released_*_val.json), \
'The mirror and the robot's drift' (its last paragraph says which records are by which release), \
'More data, both cores' (the candidate is then the release), 'The accelerometer' (the imu_odometry \
table's VOT column, from MODEL_CARD.md; the loop table's VOT rows, from results/experiments and \
results/loop_refine), 'Geometric refinement of the VO step' (the table and prose, from \
results/refine), the prose after the modality-drop table ('Which release each row is', targets, \
noinv), 'Fused with the geometric refinement' (the 16-row table with the previous release's S/SPL \
columns, the consistency prose), 'The refinement in the background', 'The Manhattan-world compass' \
(its loop table), 'On test-split scenes' (the table and prose), 'The paper's claims' (the bullets \
under the table); results/mirror_ab/README.md and results/refine/README.md (which release their \
files are)."

usage() {
  sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
}

list_steps() {
  local i entry name optin what
  for i in "${!STEPS[@]}"; do
    entry=${STEPS[$i]}
    name=${entry%%|*}; entry=${entry#*|}
    optin=${entry%%|*}; what=${entry#*|}
    printf '%2d. %-17s %s\n' $((i + 1)) "$name" "$what"
  done
}

main() {
  local list=0 arg i entry name wanted=() selected=()
  for arg in "$@"; do
    case $arg in
      --list) list=1 ;;
      --dry-run|-n) DRY_RUN=1 ;;
      -h|--help) usage; exit 0 ;;
      -*) echo "unknown option: $arg" >&2; usage >&2; exit 2 ;;
      *) wanted+=("$arg") ;;
    esac
  done
  if (( list )); then
    list_steps
    return 0
  fi
  # Resolve the named steps (numbers or names) and keep the numbered order.
  local -A pick=()
  for arg in "${wanted[@]+"${wanted[@]}"}"; do
    local found=0
    for i in "${!STEPS[@]}"; do
      name=${STEPS[$i]%%|*}
      if [[ $arg == "$name" || $arg == "$((i + 1))" ]]; then pick[$i]=1; found=1; fi
    done
    if (( ! found )); then echo "unknown step: $arg (see --list)" >&2; exit 2; fi
  done
  for i in "${!STEPS[@]}"; do
    entry=${STEPS[$i]#*|}
    if (( ${#wanted[@]} )); then
      [[ -n ${pick[$i]+x} ]] && selected+=("$i")
    elif [[ ${entry%%|*} == 0 ]]; then
      selected+=("$i")
    fi
  done

  for i in "${selected[@]}"; do
    name=${STEPS[$i]%%|*}
    if (( DRY_RUN )); then
      printf '\n# step %d: %s\n' $((i + 1)) "$name"
      "step_$name"
      continue
    fi
    mkdir -p runs/logs
    local log=runs/logs/regenerate_$name.log rc
    printf '\n=== step %d: %s (log: %s)\n' $((i + 1)) "$name" "$log"
    set +e
    ( set -e; "step_$name" ) 2>&1 | tee "$log"
    rc=${PIPESTATUS[0]}
    set -e
    if (( rc != 0 )); then
      printf 'step %d (%s) failed with status %d; see %s. Fix it and start the step again (the\nexperiment steps resume).\n' \
        $((i + 1)) "$name" "$rc" "$log" >&2
      exit "$rc"
    fi
  done
  if (( ! DRY_RUN )); then
    printf '\nDone. %s\n' "$README_BY_HAND"
  else
    printf '\n# %s\n' "$README_BY_HAND"
  fi
}

main "$@"
