#!/usr/bin/env bash
# Device bootstrap, call 2 of 2, after stage1.sh (carry .device/w2 .device/wheels [.device/cache .device/compiled
# .device/code]; call 1 ran stage1.sh with .device/w1): unpack warp-lang, install the py3.12 wheels into /tmp/site,
# restore the warp kernel cache. Source it in every later call too: `. benchmarks/device/stage2.sh`.
set -eo pipefail
if [ ! -d /tmp/site/warp ]; then
  mkdir -p /tmp/site
  cat /tmp/dev/warp.part.* | tar -xJ -C /tmp/site
  python3 -m pip install -q --no-deps --target /tmp/site .device/wheels/*.whl
  # Exudyn's extension links libGL.so.1 (its renderer), which the GPU image lacks: carried from a Debian 12 host
  [ -d .device/wheels/gl ] && cp -r .device/wheels/gl /tmp/site/gl
fi
# the image may have no C compiler: the Exudyn hot path then loads a library exported here (fidelity.exudyn._compiled.build)
[ -d .device/compiled ] && [ ! -d /tmp/site/compiled ] && cp -r .device/compiled /tmp/site/compiled
export FORWARDER_COMPILED_PREBUILT=/tmp/site/compiled
if [ -f .device/cache/warpcache.tar.gz ] && [ ! -d /root/.cache/warp ]; then
  mkdir -p /root/.cache && tar -xzf .device/cache/warpcache.tar.gz -C /root/.cache
fi
export PYTHONPATH=/tmp/site:$PWD
export LD_LIBRARY_PATH=/tmp/site/gl${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
export MUJOCO_GL=${MUJOCO_GL:-disable}  # no EGL on the GPU image; training never renders
export NCCL_NVLS_ENABLE=0 TORCH_SYMM_MEM_DISABLE_MULTICAST=1 NVSHMEM_DISABLE_NVLS=1
python3 -c "import warp, mujoco, mujoco_warp, rsl_rl, tensordict; print('stack ok', warp.__version__, mujoco.__version__)"
python3 -c "import exudyn; print('exudyn', exudyn.__version__)" 2>&1 | tail -1 || true  # fine-tunes need it; say why if not
echo "C compiler: $(command -v gcc || command -v cc || echo none)"
python3 -c "from fidelity.exudyn._compiled import build; print('compiled hot path:', build.build())" 2>&1 | tail -1 || true
set +e +o pipefail  # sourced: leave the caller's shell as it was (a later failing command must not end the call)
