#!/bin/bash
# Ablation (paper Table "network structures"): the three variants from scratch, same schedule,
# seed, data and patches: 3 front epochs + 7 all-pose epochs x 200 steps = 2,000 steps of 8 patches.
set -e
cd "$(dirname "$0")/../.."
for v in plain parallel ours; do
  .venv/bin/finger3d train --data data-cache/train-s1000 --out data-cache/runs/ablation2k-$v \
    --seed 0 --variant $v --widths 12 24 48 --head 48 --epochs-front 3 --epochs-side 7 \
    --steps 200 --threads 1 --quiet
done
.venv/bin/finger3d eval-recon --data data-cache/test-s2000 --no-ours --no-baselines \
  --variant ablation-plain=data-cache/runs/ablation2k-plain/gradnet.pt \
  --variant ablation-parallel=data-cache/runs/ablation2k-parallel/gradnet.pt \
  --variant ablation-ours=data-cache/runs/ablation2k-ours/gradnet.pt \
  --csv data-cache/evals/ablation2k.csv --quiet
