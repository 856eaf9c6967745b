#!/usr/bin/env bash
# A further sitting for the shipped vot_tiny (the s4pp release, results/sitting_s4pp): 200 000 new
# train pairs (--seed 5), the same recipe as that sitting (turns mirrored about the principal
# point, 2 epochs at lr 1e-4, batch 64, both cores, about 85 min). Re-running resumes every step.
#   bash results/sitting_s5/train.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split test --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_test
python -m sims.collect --split train --seed 5 --samples 200000 --size 80x40 --workers 2 --compression lzf --out data/vo_train_s5
resume=()
[ -f runs/vot_tiny_s5/last.safetensors ] && resume=(--resume)
# The start is results/sitting_s4pp/vot_tiny_s4pp, byte for byte the vot_tiny this sitting started
# from (vo_model/weights/vot_tiny has been this sitting's result since its release; a checkpoint
# trained again from here records init vot_tiny_s4pp instead of vot_tiny).
python -m vo_model.train --init results/sitting_s4pp/vot_tiny_s4pp --data data/vo_train_s5 --val-data data/vo_val \
    --out runs/vot_tiny_s5 --epochs 2 --batch-size 64 --lr 1e-4 --time-budget 88 --threads 2 --seed 5 \
    --mirror turns --mirror-axis principal_point "${resume[@]}"
