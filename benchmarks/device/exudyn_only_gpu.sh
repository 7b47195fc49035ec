#!/usr/bin/env bash
# One call, no warp needed (carry .device/wheels .device/compiled .device/code): install the wheels into /tmp/site,
# unpack the checkout snapshot .device/code/wt.tgz, then on the machine's CPU cores: benchmarks/exudyn_throughput.py
# (one world, then one per core) and benchmarks/exudyn_convergence.py --parts-only for CASES. Results in $OUT.
# Env: CASES, CONV_S, TPUT_S (time limits, s).
set +e
HERE=$PWD
mkdir -p /tmp/site /tmp/wt "$OUT"
[ -d /tmp/site/exudyn ] || python3 -m pip install -q --no-deps --target /tmp/site .device/wheels/*.whl > /dev/null 2>&1
[ -d .device/wheels/gl ] && cp -r .device/wheels/gl /tmp/site/
tar -xzf .device/code/wt.tgz -C /tmp/wt
cd /tmp/wt || exit 1
export PYTHONPATH=/tmp/site:/tmp/wt LD_LIBRARY_PATH=/tmp/site/gl FORWARDER_COMPILED_PREBUILT=$HERE/.device/compiled
export MUJOCO_GL=disable PYTHONUNBUFFERED=1
N=$(nproc)
python3 -c "import exudyn, mujoco, rsl_rl, tensordict; print('stack ok, exudyn', exudyn.__version__)"
echo "C compiler: $(command -v gcc || command -v cc || echo none); cores: $N"
timeout "${TPUT_S:-45}" python3 benchmarks/exudyn_throughput.py --seconds 5 --repeat 3 \
  --json "$OUT/exudyn_throughput_1core.json" > "$OUT/tput_1core.log" 2>&1
echo "throughput 1 core: rc $?"; tail -13 "$OUT/tput_1core.log"
timeout "${TPUT_S:-45}" python3 benchmarks/exudyn_throughput.py --seconds 5 --repeat 2 --workers "$N" \
  --json "$OUT/exudyn_throughput_${N}core.json" > "$OUT/tput_${N}core.log" 2>&1
echo "throughput $N cores: rc $?"; tail -13 "$OUT/tput_${N}core.log"
timeout "${CONV_S:-300}" python3 benchmarks/exudyn_convergence.py --episodes 256 --num-envs 32 --workers "$N" \
  --cases ${CASES:-0.5:0.5 2:0.25} --parts-only --json "$OUT/conv/exudyn_convergence.json" > "$OUT/conv.log" 2>&1
echo "convergence: rc $?"; tail -20 "$OUT/conv.log"
