#!/usr/bin/env bash
# Evaluate the candidate of this sitting (runs/vot_tiny_s5/best, copied here as vot_tiny_s5) on
# the 4 000 val and test pairs (every modality subset) and write its card; the shipped model's
# figures on the same pairs are results/sitting_s4pp/eval_{val,test}_none.json.
#   bash results/sitting_s5/evaluate.sh [CHECKPOINT]
set -euo pipefail
cd "$(dirname "$0")/../.."
CKPT=${1:-results/sitting_s5/vot_tiny_s5}
OUT=results/sitting_s5
for split in val test; do
  python -m vo_model.evaluate --checkpoint "$CKPT" --data data/vo_$split \
      --modalities rgb,depth depth rgb none --threads 2 --tta none \
      --json $OUT/eval_${split}_none.json > $OUT/eval_${split}_none.txt
done
python -m vo_model.card --checkpoint "$CKPT" --eval $OUT/eval_val_none.json \
    --compare "test split=$OUT/eval_test_none.json" \
              "shipped vot_tiny, val=results/sitting_s4pp/eval_val_none.json" \
    --note "A candidate, not shipped: the shipped vot_tiny (results/sitting_s4pp) trained one more sitting of 2 epochs (6 250 steps) on 200 000 new train pairs (--seed 5) with --mirror turns --mirror-axis principal_point, lr 1e-4, batch 64, both cores (results/sitting_s5/README.md)." \
    --out $OUT/MODEL_CARD.md
