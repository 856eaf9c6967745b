#!/usr/bin/env bash
# The no-invariance twin of results/sitting_s5: the shipped vot_tiny_noinv given the same sitting
# (the same 200 000 train pairs, --seed 5, turns mirrored about the principal point, 2 epochs at lr
# 1e-4, both cores), with both modalities in every batch (--modality-probs rgb+depth:1). It runs in
# parts of --time-budget minutes: the training state of the last part is kept in state/ so that the
# next part resumes it (`--resume` needs the same arguments and the same data, which the collection
# command reproduces byte for byte).
#   bash results/sitting_s5_noinv/train.sh [BUDGET_MIN]
set -euo pipefail
cd "$(dirname "$0")/../.."
here=results/sitting_s5_noinv
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split train --seed 5 --samples 200000 --size 80x40 --workers 2 --compression lzf --out data/vo_train_s5
out=runs/vot_tiny_noinv_s5
resume=()
if [ -f $out/last.safetensors ]; then
  resume=(--resume)
elif [ -f $here/state/last.safetensors ]; then
  mkdir -p $out && cp $here/state/* $out/ && resume=(--resume)
  # The best epoch so far: a resumed run writes best.* only when it beats the recorded best_val.
  if [ -f $here/vot_tiny_noinv_s5.safetensors ]; then
    cp $here/vot_tiny_noinv_s5.safetensors $out/best.safetensors
    cp $here/vot_tiny_noinv_s5.json $out/best.json
  fi
fi
# The start is results/sitting_s4pp_noinv/vot_tiny_noinv_s4pp, byte for byte the vot_tiny_noinv this
# sitting started from (vo_model/weights/vot_tiny_noinv has been this sitting's result since its
# release; a checkpoint trained again from here records init vot_tiny_noinv_s4pp).
python -m vo_model.train --init results/sitting_s4pp_noinv/vot_tiny_noinv_s4pp --data data/vo_train_s5 --val-data data/vo_val \
    --out $out --epochs 2 --batch-size 64 --lr 1e-4 --time-budget "${1:-85}" --threads 2 --seed 5 \
    --mirror turns --mirror-axis principal_point --modality-probs rgb+depth:1 "${resume[@]}"
mkdir -p $here/state && cp $out/last.safetensors $out/last.json $out/log.csv $here/state/
if [ -f $out/best.safetensors ]; then
  cp $out/best.safetensors $here/vot_tiny_noinv_s5.safetensors
  cp $out/best.json $here/vot_tiny_noinv_s5.json
fi
