#!/usr/bin/env bash
# Bring the compiled warp kernels back (keep them in .device/cache/ to skip the ~2.5 min first compile next time).
set -euo pipefail
mkdir -p "$OUT"
tar -czf "$OUT/warpcache.tar.gz" -C /root/.cache warp
ls -la "$OUT/warpcache.tar.gz"
