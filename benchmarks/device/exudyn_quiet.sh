#!/usr/bin/env bash
# One call on the GPU machine's idle CPU cores, no warp needed (carry .device/wheels .device/compiled .device/code,
# and .device/parts when an earlier call left episode chunks): install the py3.12 wheels into /tmp/site, unpack the
# checkout snapshot .device/code/wt.tgz (the committed state the numbers belong to), then
#   1. benchmarks/exudyn_throughput.py: one world on the idle machine, then one world per core on all cores;
#   2. with FMU_EQ=1, benchmarks/fmu_equivalence.py (64 episodes, model vs the reference circuit FMU);
#   3. benchmarks/exudyn_convergence.py --parts-only over CASES with one Exudyn worker per core, resuming from the
#      carried chunks (.device/parts/conv_parts.tgz) and stopping at CONV_S seconds; every finished chunk comes back
#      in $OUT/conv_parts.tgz (merge here with --merge-parts).
# Env: TPUT (0 = skip the throughput), FMU_EQ, TPUT_S, FMU_S, CONV_S (time limits, s), CASES, NUM_ENVS (worlds
# per chunk).
set +e
HERE=$PWD
mkdir -p /tmp/site /tmp/wt "$OUT"
[ -d /tmp/site/exudyn ] || python3 -m pip install -q --no-deps --target /tmp/site .device/wheels/*.whl > /dev/null 2>&1
[ -d .device/wheels/gl ] && cp -r .device/wheels/gl /tmp/site/
tar -xzf .device/code/wt.tgz -C /tmp/wt
[ -f .device/parts/conv_parts.tgz ] && tar -xzf .device/parts/conv_parts.tgz -C /tmp/wt
cd /tmp/wt || exit 1
export PYTHONPATH=/tmp/site:/tmp/wt LD_LIBRARY_PATH=/tmp/site/gl FORWARDER_COMPILED_PREBUILT=$HERE/.device/compiled
export MUJOCO_GL=disable PYTHONUNBUFFERED=1
N=$(nproc)
{ lscpu | grep -E "Model name|^CPU\(s\)|Thread|MHz"; uptime; } | tee "$OUT/machine.txt"
python3 -c "import exudyn, mujoco, rsl_rl, tensordict; print('stack ok, exudyn', exudyn.__version__)"
if [ "${TPUT:-1}" != 0 ]; then
  timeout "${TPUT_S:-60}" python3 benchmarks/exudyn_throughput.py --seconds 5 --repeat 3 \
    --json "$OUT/exudyn_throughput_1core.json" > "$OUT/tput_1core.log" 2>&1
  echo "throughput 1 core: rc $?"; tail -12 "$OUT/tput_1core.log"
  timeout "${TPUT_S:-60}" python3 benchmarks/exudyn_throughput.py --seconds 5 --repeat 2 --workers "$N" \
    --json "$OUT/exudyn_throughput_${N}core.json" > "$OUT/tput_${N}core.log" 2>&1
  echo "throughput $N cores: rc $?"; tail -12 "$OUT/tput_${N}core.log"
fi
if [ "${FMU_EQ:-0}" != 0 ]; then
  timeout "${FMU_S:-180}" python3 benchmarks/fmu_equivalence.py --episodes 64 --workers "$N" \
    --json "$OUT/fmu_equivalence.json" > "$OUT/fmu_equivalence.log" 2>&1
  echo "fmu_equivalence: rc $?"; tail -8 "$OUT/fmu_equivalence.log"
fi
timeout "${CONV_S:-420}" python3 benchmarks/exudyn_convergence.py --episodes 256 --num-envs "${NUM_ENVS:-64}" \
  --workers "$N" --cases ${CASES:-2:0.25 0.5:0.125 1:0.25 2:0.0625} --parts-only \
  --json out/exudyn_convergence.json > "$OUT/conv.log" 2>&1
echo "convergence: rc $?"; tail -8 "$OUT/conv.log"
tar -czf "$OUT/conv_parts.tgz" out/exudyn_convergence.parts 2>/dev/null
find out/exudyn_convergence.parts -name 'chunk_*.json' | sort
