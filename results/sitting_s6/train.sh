#!/usr/bin/env bash
# A sixth sitting for the shipped pair (the release of results/sitting_s5): 200 000 new train pairs
# (--seed 6), the recipe of the last two sittings (turns mirrored about the principal point, 2
# epochs at lr 1e-4 with the cosine decay, batch 64, both cores). MODEL is inv (vot_tiny, modality
# invariant) or noinv (its twin, both modalities in every batch); both train on the same pairs.
# It runs in parts of --time-budget minutes: the training state of the last part is kept in
# state_MODEL/ so that the next part (a later session) resumes it; `--resume` needs the same
# arguments and the same data, which the collection command reproduces byte for byte.
#   bash results/sitting_s6/train.sh MODEL [BUDGET_MIN]
set -euo pipefail
cd "$(dirname "$0")/../.."
here=results/sitting_s6
model=${1:?usage: train.sh inv|noinv [BUDGET_MIN]}
case $model in
  # The starts are the sitting_s5 results, byte for byte the shipped vot_tiny / vot_tiny_noinv.
  inv) name=vot_tiny_s6; init=results/sitting_s5/vot_tiny_s5; extra=() ;;
  noinv) name=vot_tiny_noinv_s6; init=results/sitting_s5_noinv/vot_tiny_noinv_s5; extra=(--modality-probs rgb+depth:1) ;;
  *) echo "MODEL must be inv or noinv, got '$model'" >&2; exit 2 ;;
esac
python -m sims.collect --split val --samples 4000 --size 80x40 --workers 2 --compression lzf --out data/vo_val
python -m sims.collect --split train --seed 6 --samples 200000 --size 80x40 --workers 2 --compression lzf --out data/vo_train_s6
out=runs/$name
state=$here/state_$model
resume=()
if [ -f $out/last.safetensors ]; then
  resume=(--resume)
elif [ -f $state/last.safetensors ]; then
  mkdir -p $out && cp $state/* $out/ && resume=(--resume)
  # The best epoch so far: a resumed run writes best.* only when it beats the recorded best_val.
  if [ -f $here/$name.safetensors ]; then
    cp $here/$name.safetensors $out/best.safetensors
    cp $here/$name.json $out/best.json
  fi
fi
python -m vo_model.train --init $init --data data/vo_train_s6 --val-data data/vo_val \
    --out $out --epochs 2 --batch-size 64 --lr 1e-4 --time-budget "${2:-88}" --threads 2 --seed 6 \
    --mirror turns --mirror-axis principal_point "${extra[@]}" "${resume[@]}"
mkdir -p $state && cp $out/last.safetensors $out/last.json $out/log.csv $state/
if [ -f $out/best.safetensors ]; then
  cp $out/best.safetensors $here/$name.safetensors
  cp $out/best.json $here/$name.json
fi
