#!/usr/bin/env bash
# One-call GPU attempt at the 94 % bar (after stage1.sh with .device/w1, then .device/w2; carry .device/wheels
# .device/cache): bootstrap, continue the shipped policy with 8192 envs for TRAIN_S seconds, choose the checkpoint on
# 4096 validation episodes (seed 4242), evaluate it on 1024 fresh episodes (seed 777), bring everything back in $OUT.
set -o pipefail
. benchmarks/device/stage2.sh || exit 1
R=/tmp/runs/A8k; mkdir -p "$R" "$OUT"
timeout "${TRAIN_S:-330}" python3 -m policies.train --device cuda --out "$R" --init-from policies/checkpoints/dart_dr.pt \
  --init-critic --start-stage 1 --stage-iterations 5000 --chunk 10 --schedule fixed --entropy-coef 0 --seed 3 \
  --num-envs 8192 --lr 5e-5 > "$OUT/train.log" 2>&1
tail -c 1500 "$OUT/train.log"
python3 -m policies.select --run "$R" --top "${SEL_TOP:-4}" --episodes 4096 --seed 4242 --device cuda > "$OUT/select.log" 2>&1
tail -5 "$OUT/select.log"
python3 -m policies.evaluate --checkpoint "$R/validated.pt" --episodes 1024 --seed 777 --device cuda \
  --json "$OUT/eval_1024_seed777.json" > "$OUT/eval.log" 2>&1
tail -3 "$OUT/eval.log"
cp "$R"/validated.pt "$R"/validated.json "$R"/selection.json "$R"/metrics.csv "$R"/progress.json "$OUT/" 2>/dev/null
[ -f "$R/curve.png" ] && cp "$R/curve.png" "$OUT/"
nvidia-smi --query-gpu=name --format=csv,noheader
ls -la "$OUT"
