#!/usr/bin/env bash
# On the GPU machine after `. benchmarks/device/stage2.sh` (carry .device/code/wt.tgz too: a snapshot of the
# checkout, `git archive`-like, the jobs run from, so they measure exactly a committed state). Results come back in $OUT:
# 1. benchmarks/exudyn_throughput.py on the idle machine (one world, then one world per core on all cores);
# 2. side by side: benchmarks/ppo_throughput.py on the GPU (pinned to cores 0-1) and
#    benchmarks/exudyn_convergence.py --parts-only on the other cores (resumable chunks, merged later with
#    --merge-parts). Env: TPUT_S, CONV_S, AFTER_S (time limits, s), ITERS (timed PPO iterations per variant),
#    CASES (convergence cases).
set +e
mkdir -p "$OUT" /tmp/wt
export PYTHONUNBUFFERED=1
EX=$PWD
if [ -f .device/code/wt.tgz ]; then tar -xzf .device/code/wt.tgz -C /tmp/wt && EX=/tmp/wt; fi
N=$(nproc)
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
# one world on the otherwise idle machine, then one per core on all cores at once
(cd "$EX" && PYTHONPATH=/tmp/site:$EX timeout "${TPUT_S:-60}" python3 benchmarks/exudyn_throughput.py --seconds 5 \
  --repeat 3 --json "$OUT/exudyn_throughput_1core.json" > "$OUT/exudyn_throughput_1core.log" 2>&1)
echo "exudyn_throughput 1 core: rc $?"; tail -14 "$OUT/exudyn_throughput_1core.log"
(cd "$EX" && PYTHONPATH=/tmp/site:$EX timeout "${TPUT_S:-60}" python3 benchmarks/exudyn_throughput.py --seconds 5 \
  --repeat 2 --workers "$N" --json "$OUT/exudyn_throughput_${N}core.json" > "$OUT/exudyn_throughput_${N}core.log" 2>&1)
echo "exudyn_throughput $N cores: rc $?"; tail -14 "$OUT/exudyn_throughput_${N}core.log"
(cd "$EX" && PYTHONPATH=/tmp/site:$EX taskset -c 2-$((N - 1)) timeout "${CONV_S:-420}" python3 \
  benchmarks/exudyn_convergence.py --episodes 256 --num-envs 32 --workers $((N - 2)) \
  --cases ${CASES:-0.5:0.5 1:1 2:1 2:0.25} --parts-only --json "$OUT/conv/exudyn_convergence.json" \
  > "$OUT/convergence.log" 2>&1) &
CONV=$!
(cd "$EX" && PYTHONPATH=/tmp/site:$EX taskset -c 0-1 timeout "${AFTER_S:-420}" python3 benchmarks/ppo_throughput.py \
  --device cuda --num-envs 8192 16384 --iterations "${ITERS:-6}" --label "${LABEL:-this checkout}" \
  --json "$OUT/ppo_throughput.json" > "$OUT/ppo.log" 2>&1)
echo "ppo_throughput: rc $?"; grep -E "envs:|env steps/s|ratio|Error|Traceback" "$OUT/ppo.log" | tail -30
wait $CONV; echo "convergence: rc $?"; tail -5 "$OUT/convergence.log"
bash benchmarks/device/save_cache.sh
ls -la "$OUT" | head -20
