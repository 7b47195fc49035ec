#!/usr/bin/env bash
# On the GPU machine after stage2.sh: train (time-limited, resumable), evaluate on 1024 fresh episodes, pack results.
# Usage: bash benchmarks/device/train_gpu.sh NAME TIME_LIMIT_S [extra policies.train args...]
set -eo pipefail
name=$1; limit=$2; shift 2
run=/tmp/runs/$name
mkdir -p "$run" "$OUT"
if [ -f .device/cache/$name.tar.gz ] && [ ! -f "$run/progress.json" ]; then tar -xzf .device/cache/$name.tar.gz -C /tmp/runs; fi
python3 -m policies.train --device cuda --out "$run" --time-limit-s "$limit" "$@" 2>&1 \
  | grep -v -E "^(Module|\s*$)" | grep -E "PPO:|curriculum|resumed|paused|Error|error|Traceback|File" | tail -40 || true
best=$(python3 -c "import json,sys; p=json.load(open('$run/progress.json')); b=p['best']; print(b[max(b, key=int)]['path'])")
python3 -m policies.evaluate --checkpoint "$run/$best" --episodes 1024 --device cuda --seed 777 --json "$run/eval_1024.json" \
  2>&1 | grep -E "evaluate:|Error|error" | tail -3
tar -czf "$OUT/$name.tar.gz" -C /tmp/runs --exclude='model_*.pt' --exclude='events.*' --exclude='git' "$name"
cp "$run/eval_1024.json" "$OUT/" 2>/dev/null || true
ls -la "$OUT"
