#!/usr/bin/env bash
# On a machine with network, from a fresh clone: every file a GPU machine without network needs, under .device/
# (git-ignored), sized for uploads of at most 64 MiB together with the working tree:
#   .device/w1/warp.part.aa           first part of the warp-lang archive      (upload 1: stage1.sh)
#   .device/w2/warp.part.ab           second part                              (upload 2: stage1.sh, then stage2.sh)
#   .device/wheels/*.whl              the other py3.12 wheels the GPU image lacks (upload 2)
# The first part is 52 MiB so that it travels with a working tree of up to 12 MiB.
# Usage: bash benchmarks/device/prepare.sh [PYTHON_VERSION]   (default 3.12, the GPU image's Python)
# Training and the low-fidelity benchmarks need only these; Exudyn/FMPy wheels are added with EXUDYN=1.
set -euo pipefail
cd "$(dirname "$0")/../.."
py=${1:-3.12}
pin() { grep -oE "\"$1==[^\"]+\"" pyproject.toml | tr -d '"'; }  # the pinned version of a dependency
dl() {
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$py" --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform any -d "$1" "${@:2}"
}
rm -rf .device/w1 .device/w2 .device/wheels
mkdir -p .device/w1 .device/w2 .device/wheels
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
# warp-lang: the wheel without its CPU JIT (warp-clang.so) and example assets, xz-compressed and split in two
dl "$tmp" "$(pin warp-lang)"
(cd "$tmp" && unzip -q warp_lang-*.whl && rm -f warp/bin/warp-clang.so && rm -rf warp/examples/assets warp_lang-*.whl)
tar -C "$tmp" -cf - warp $(cd "$tmp" && ls -d warp_lang-*.dist-info) | xz -T0 -7 | split -b 52m - .device/w1/warp.part.
mv .device/w1/warp.part.ab .device/w2/
[ ! -e .device/w1/warp.part.ac ] || { echo "prepare.sh: warp archive needs more than two parts"; exit 1; }
# the simulation stack and the requirements the image lacks (its package list: the device notes); mujoco-studio (the
# interactive viewer, 8.7 MB) and PyOpenGL (3 MB) stay behind: nothing on a machine without a display imports them
# (training runs with MUJOCO_GL=disable), and their room carries the warp kernel cache and a start checkpoint
dl .device/wheels "$(pin mujoco)" "mujoco-core==$(pin mujoco | cut -d= -f3)" \
  "$(pin mujoco-warp)" "$(pin rsl-rl-lib)" "$(pin tensordict)" glfw GitPython gitdb smmap "pyvers<0.3,>=0.2"
if [ -n "${EXUDYN:-}" ]; then dl .device/wheels "$(pin exudyn)" "$(pin fmpy)"; fi
tree=$(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1)
for up in "w1" "w2 wheels"; do
  size=$tree; for d in $up; do size=$((size + $(du -sb ".device/$d" | cut -f1))); done
  echo "upload ($up): $((size / 1048576)) MiB with the working tree (limit 64)"
done
ls -la .device/w1 .device/w2 .device/wheels
