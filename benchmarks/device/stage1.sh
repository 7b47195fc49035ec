#!/usr/bin/env bash
# Device bootstrap, both calls: keep the carried part of the warp-lang archive in /tmp (call 1 carries .device/w1,
# call 2 .device/w2 with .device/wheels: each call's carry must stay under the 64 MiB limit with the tree).
# benchmarks/device/prepare.sh makes the parts.
set -euo pipefail
mkdir -p /tmp/dev
cp .device/w*/warp.part.* /tmp/dev/
ls -la /tmp/dev
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
