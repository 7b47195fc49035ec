#!/usr/bin/env bash
# Device bootstrap, call 1 of 2: keep the first part of the warp-lang archive in /tmp (carry .device/w1).
set -euo pipefail
mkdir -p /tmp/dev
cp .device/w1/warp.part.aa /tmp/dev/
ls -la /tmp/dev
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
