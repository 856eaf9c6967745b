#!/usr/bin/env bash
# Evaluate the twin of this sitting (runs/vot_tiny_noinv_s5/best, copied here as
# vot_tiny_noinv_s5) on the 4 000 val and test pairs, with both modalities and with each alone.
#   bash results/sitting_s5_noinv/evaluate.sh [CHECKPOINT]
set -euo pipefail
cd "$(dirname "$0")/../.."
CKPT=${1:-results/sitting_s5_noinv/vot_tiny_noinv_s5}
OUT=results/sitting_s5_noinv
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split test --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_test
for split in val test; do
  python -m vo_model.evaluate --checkpoint "$CKPT" --data data/vo_$split \
      --modalities rgb,depth depth rgb --threads 2 --json $OUT/eval_${split}.json > $OUT/eval_${split}.txt
done
