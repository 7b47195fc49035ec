#!/usr/bin/env bash
# On the GPU machine after stage2.sh: oracle-DAgger warm start → evaluate → PPO on the final curriculum stage
# (rsl-rl, from the warm start, critic warm-up) → evaluate → pack everything into $OUT/NAME.tar.gz.
# Usage: bash benchmarks/device/dagger_ppo_gpu.sh NAME PPO_TIME_LIMIT_S [extra policies.train args...]
# Env (DEVICE=cpu and EVAL_EPISODES for a local dry run): EPISODES (demonstrations and per DAgger round, default 8192), ROUNDS (default 6), ENVS (default 4096),
# NOISE (DART action noise on the demonstrations, policies.pretrain --noise-std), ADRBC=1 (demonstrations with the
# slow-actuator randomization, --actuator-dr; PPO gets the same randomization only if --actuator-dr is passed),
# DRBC=1 (demonstrations under the scene DR on a level machine: --dr --dr-max-incline-deg 0), GEN=1 (generalization
# table of the clone, GEN_EPISODES per scenario, default 1024, seed 2024).
set -eo pipefail
name=$1; limit=$2; shift 2
run=/tmp/runs/$name
mkdir -p "$run" "$OUT"
filt() { grep -v -E "^(Module|\s*$)" | grep -E "$1" | tail -${2:-30} || true; }
if [ ! -f "$run/bc/bc.pt" ]; then
  python3 -m policies.pretrain --device "${DEVICE:-cuda}" --num-envs "${ENVS:-4096}" --episodes "${EPISODES:-8192}" --epochs "${EPOCHS:-100}" \
    --dagger-rounds "${ROUNDS:-6}" --batch 16384 ${NOISE:+--noise-std "$NOISE"} ${ADRBC:+--actuator-dr} \
    ${DRBC:+--dr --dr-max-incline-deg 0} --seed "${SEED:-0}" --out "$run/bc" 2>&1 | filt '^\{"episodes|demonstrations: .*(8192|16384)|Error|Traceback|File'
  python3 -m policies.evaluate --checkpoint "$run/bc/bc.pt" --episodes "${EVAL_EPISODES:-1024}" --device "${DEVICE:-cuda}" --seed 777 \
    --json "$run/bc/eval_1024.json" 2>&1 | filt "evaluate:|Error|error" 3
  tar -czf "$OUT/$name.bc.tar.gz" -C /tmp/runs "$name/bc"  # the clone comes back even if the call is cut later
fi
if [ -n "$GEN" ] && [ ! -f "$run/bc/generalization.json" ]; then
  python3 benchmarks/generalization.py --checkpoint "$run/bc/bc.pt" --episodes "${GEN_EPISODES:-1024}" --seed 2024 \
    --device "${DEVICE:-cuda}" --tag "$name" --json "$run/bc/generalization.json" 2>&1 | filt "^\||Error|error" 30
fi
if [ "$limit" -gt 0 ]; then
  python3 -m policies.train --device "${DEVICE:-cuda}" --out "$run/ppo" --init-from "$run/bc/bc.pt" --start-stage 1 \
    --time-limit-s "$limit" "$@" 2>&1 | filt "PPO:|curriculum|resumed|paused|initialized|Error|error|Traceback|File" 20
  best=$(python3 -c "import json; p=json.load(open('$run/ppo/progress.json')); b=p['best']; print(b[max(b, key=int)]['path'])")
  python3 -m policies.evaluate --checkpoint "$run/ppo/$best" --episodes "${EVAL_EPISODES:-1024}" --device "${DEVICE:-cuda}" --seed 777 \
    --json "$run/ppo/eval_1024.json" 2>&1 | filt "evaluate:|Error|error" 3
  python3 -m policies.evaluate --checkpoint "$run/ppo/last.pt" --episodes "${EVAL_EPISODES:-1024}" --device "${DEVICE:-cuda}" --seed 777 \
    --json "$run/ppo/eval_last_1024.json" 2>&1 | filt "evaluate:|Error|error" 3
fi
tar -czf "$OUT/$name.tar.gz" -C /tmp/runs --exclude='model_*.pt' --exclude='events.*' --exclude='git' "$name"
ls -la "$OUT"
