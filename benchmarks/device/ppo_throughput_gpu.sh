#!/usr/bin/env bash
# On the GPU machine after stage2.sh: benchmarks/ppo_throughput.py at 8192 and 16384 envs (all variants), then — if
# .device/orig holds the environment files as they were before their host-synchronization edits — the environment
# and the rsl-rl loop once more with those files, for the before/after comparison. Results, logs and the warp kernel
# cache come back in $OUT. Env: AFTER_S / BEFORE_S (time limits, s), ITERS (timed iterations per variant).
set +e
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
timeout "${AFTER_S:-330}" python3 benchmarks/ppo_throughput.py --device cuda --num-envs 8192 16384 \
  --iterations "${ITERS:-8}" --op-counts --label "${LABEL:-this checkout}" --json "$OUT/ppo_throughput.json" > "$OUT/after.log" 2>&1
echo "after: rc $?"
grep -E "envs:|env steps/s|Error|error|Traceback" "$OUT/after.log" | grep -v "^Module" | tail -40
if [ -d .device/orig ] && [ "${BEFORE_S:-200}" -gt 0 ]; then
  rm -rf /tmp/orig && mkdir -p /tmp/orig
  cp -r fidelity policies benchmarks hydraulics transfer /tmp/orig/ && cp -r .device/orig/fidelity/. /tmp/orig/fidelity/
  (cd /tmp/orig && PYTHONPATH=/tmp/site:/tmp/orig timeout "${BEFORE_S:-200}" python3 benchmarks/ppo_throughput.py \
    --device cuda --num-envs 8192 16384 --variants rsl --iterations "${ITERS:-8}" \
    --label "environment before the host-synchronization edits" --json "$OUT/ppo_throughput_before.json" \
    > "$OUT/before.log" 2>&1)
  echo "before: rc $?"
  grep -E "envs:|env steps/s|Error|error|Traceback" "$OUT/before.log" | grep -v "^Module" | tail -12
fi
bash benchmarks/device/save_cache.sh
ls -la "$OUT"
