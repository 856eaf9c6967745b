#!/usr/bin/env bash
# Evaluate this sitting's candidates (vot_tiny_s6, vot_tiny_noinv_s6, copied here by train.sh) on
# the 4 000 val and test pairs, every modality subset each takes (vot_tiny also none), and write
# vot_tiny_s6's card. The shipped models' figures on the same pairs are
# results/sitting_s5/eval_{val,test}_none.json and results/sitting_s5_noinv/eval_{val,test}.json.
#   bash results/sitting_s6/evaluate.sh [inv|noinv ...]   (default: both)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=results/sitting_s6
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split test --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_test
models=("$@")
[ ${#models[@]} -gt 0 ] || models=(inv noinv)
for m in "${models[@]}"; do
  case $m in
    inv) name=vot_tiny_s6; subsets=(rgb,depth depth rgb none) ;;
    noinv) name=vot_tiny_noinv_s6; subsets=(rgb,depth depth rgb) ;;
    *) echo "MODEL must be inv or noinv, got '$m'" >&2; exit 2 ;;
  esac
  for split in val test; do
    python -m vo_model.evaluate --checkpoint $OUT/$name --data data/vo_$split --modalities "${subsets[@]}" \
        --threads 2 --tta none --json $OUT/eval_${name}_${split}.json > $OUT/eval_${name}_${split}.txt
  done
done
if [ -f $OUT/eval_vot_tiny_s6_val.json ]; then
  python -m vo_model.card --checkpoint $OUT/vot_tiny_s6 --eval $OUT/eval_vot_tiny_s6_val.json \
      --compare "test split=$OUT/eval_vot_tiny_s6_test.json" \
                "shipped vot_tiny, val=results/sitting_s5/eval_val_none.json" \
      --note "A candidate, not shipped: the shipped vot_tiny (results/sitting_s5) trained one more sitting of 2 epochs (6 250 steps) on 200 000 new train pairs (--seed 6) with --mirror turns --mirror-axis principal_point, lr 1e-4, batch 64, both cores (results/sitting_s6/README.md)." \
      --out $OUT/MODEL_CARD.md
fi
