#!/usr/bin/env bash
# Device bootstrap, calls 1 and 2 of 3: keep the carried part of the warp-lang archive in /tmp
# (call 1 carries .device/w1, call 2 .device/w2: each call's carry must stay under the 64 MiB limit with the tree).
set -euo pipefail
mkdir -p /tmp/dev
cp .device/w*/warp.part.* /tmp/dev/
ls -la /tmp/dev
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
