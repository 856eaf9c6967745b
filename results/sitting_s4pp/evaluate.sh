#!/usr/bin/env bash
# Evaluate the candidate of this sitting (runs/vot_tiny_s4pp/best, copied here as vot_tiny_s4pp)
# on the 4 000 val and test pairs, plain and with the turns' mirror TTA, and write its card.
#   bash results/sitting_s4pp/evaluate.sh [CHECKPOINT]
set -euo pipefail
cd "$(dirname "$0")/../.."
CKPT=${1:-results/sitting_s4pp/vot_tiny_s4pp}
OUT=results/sitting_s4pp
for split in val test; do
  for tta in none mirror_turns; do
    python -m vo_model.evaluate --checkpoint "$CKPT" --data data/vo_$split \
        --modalities rgb,depth depth rgb none --threads 2 --tta $tta \
        --json $OUT/eval_${split}_$tta.json > $OUT/eval_${split}_$tta.txt
  done
done
python -m vo_model.card --checkpoint "$CKPT" --eval $OUT/eval_val_none.json \
    --compare "test split=$OUT/eval_test_none.json" \
              "val, mirror TTA on turns=$OUT/eval_val_mirror_turns.json" \
              "shipped vot_tiny, val=results/mirror_tta/vot_tiny_val_none.json" \
    --note "A candidate, not shipped: the shipped vot_tiny trained one more sitting of 2 epochs (6 250 steps, 85 min) on 200 000 new train pairs (--seed 4) with --mirror turns --mirror-axis principal_point, lr 1e-4, batch 64, both cores (results/sitting_s4pp/README.md)." \
    --out $OUT/MODEL_CARD.md
