#!/bin/bash
# A/B of the mirror's axis: one short fine-tune of the s5 candidate (64k pairs of vo_train_s3, 1 epoch, lr 5e-5)
# with each axis, then the val evaluation with RGB + depth.
set -e
cd "$(dirname "$0")/../.."
for axis in principal_point image_centre; do
  python -m vo_model.train --init runs/vot_tiny_s5/best --data data/vo_train_s3 --limit 64000 --val-data data/vo_val \
    --out runs/ab_mirror_$axis --epochs 1 --batch-size 64 --lr 5e-5 --threads 2 --seed 6 --mirror turns \
    --mirror-axis $axis --modality-probs rgb:0.1,depth:0.3,rgb+depth:0.6 --quiet
  python -m vo_model.evaluate --checkpoint runs/ab_mirror_$axis/best --data data/vo_val --modalities rgb,depth \
    --threads 2 --json runs/ab_mirror_$axis/eval_val.json > runs/ab_mirror_$axis/eval_val.txt
done
