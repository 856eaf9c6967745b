#!/usr/bin/env bash
# One more sitting for the shipped vot_tiny: 200 000 new train pairs (--seed 4), the turns
# mirrored about the principal point, 2 epochs at lr 1e-4 on both cores (~70 min), after
# collecting the 4 000 val and test pairs it is evaluated on. Re-running resumes every step.
#   bash results/sitting_s4pp/train.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split test --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_test
python -m sims.collect --split train --seed 4 --samples 200000 --size 80x40 --workers 2 --compression lzf --out data/vo_train_s4
resume=()
[ -f runs/vot_tiny_s4pp/last.safetensors ] && resume=(--resume)
python -m vo_model.train --init vo_model/weights/vot_tiny --data data/vo_train_s4 --val-data data/vo_val \
    --out runs/vot_tiny_s4pp --epochs 2 --batch-size 64 --lr 1e-4 --time-budget 85 --threads 2 --seed 4 \
    --mirror turns --mirror-axis principal_point "${resume[@]}"
