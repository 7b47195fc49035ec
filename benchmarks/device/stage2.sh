#!/usr/bin/env bash
# Device bootstrap, call 3 of 3 (carry .device/wheels [.device/cache]; stage1.sh ran with .device/w1, then .device/w2):
# unpack warp-lang, install the
# py3.12 wheels into /tmp/site, restore the warp kernel cache. Source it: `. benchmarks/device/stage2.sh`.
set -eo pipefail
if [ ! -d /tmp/site/warp ]; then
  mkdir -p /tmp/site
  cat /tmp/dev/warp.part.* | tar -xJ -C /tmp/site
  python3 -m pip install -q --no-deps --target /tmp/site .device/wheels/*.whl
fi
if [ -f .device/cache/warpcache.tar.gz ] && [ ! -d /root/.cache/warp ]; then
  mkdir -p /root/.cache && tar -xzf .device/cache/warpcache.tar.gz -C /root/.cache
fi
export PYTHONPATH=/tmp/site:$PWD
export MUJOCO_GL=${MUJOCO_GL:-disable}  # no EGL on the GPU image; training never renders
export NCCL_NVLS_ENABLE=0 TORCH_SYMM_MEM_DISABLE_MULTICAST=1 NVSHMEM_DISABLE_NVLS=1
python3 -c "import warp, mujoco, mujoco_warp, rsl_rl, tensordict; print('stack ok', warp.__version__, mujoco.__version__)"
