#!/usr/bin/env bash
# Device jobs, run after `. benchmarks/device/stage2.sh` on the GPU machine. Every job is resumable and
# detached (setsid), so it keeps running between calls while the machine stays warm; each call ends with `pack`.
#   bash benchmarks/device/jobs.sh start        launch the jobs that are not running (opt-in: A8K=1 A4K=1 ADR=1 DR=1
#                                               CUR=1 continuations/comparisons; the Exudyn fine-tune FT unless NOFT=1)
#   bash benchmarks/device/jobs.sh dart NAME [policies.train args]   DART clone → PPO → evaluation (NOISE, ADRBC)
#   bash benchmarks/device/jobs.sh ft_adr       fine-tune the slow-actuator policy (ADR) in Exudyn, as it is now
#   bash benchmarks/device/jobs.sh wait SECONDS  show progress every minute for SECONDS
#   bash benchmarks/device/jobs.sh pack          copy the small results into $OUT
#   bash benchmarks/device/jobs.sh stop NAME...  stop jobs (by name)
set -o pipefail
# environment variables do not survive between device calls: without stage2.sh the jobs would run without the stack
python3 -c "import rsl_rl, mujoco_warp" 2>/dev/null || { echo "jobs.sh: source benchmarks/device/stage2.sh in this call first"; exit 2; }
J=/tmp/jobs; R=/tmp/runs; mkdir -p "$J" "$R"
SHIPPED=$PWD/policies/checkpoints/dart_dr.pt
export OMP_NUM_THREADS=2 MKL_NUM_THREADS=2 PYTHONUNBUFFERED=1

job() {  # job NAME command...: start unless running
  local name=$1; shift
  if [ -f "$J/$name.done" ]; then echo "$name finished"; return; fi
  if [ -f "$J/$name.pid" ] && kill -0 "$(cat "$J/$name.pid")" 2>/dev/null; then echo "$name running"; return; fi
  setsid nohup bash -c "$* && touch $J/$name.done" >>"$J/$name.log" 2>&1 < /dev/null &
  echo $! >"$J/$name.pid"; echo "$name started (pid $!)"
}

cont() {  # PPO continuation of the shipped policy on the final stage: cont NAME [policies.train args...]
  local name=$1; shift
  job "$name" python3 -m policies.train --device cuda --out "$R/$name" --init-from "$SHIPPED" --init-critic \
    --start-stage 1 --stage-iterations 5000 --chunk 10 --schedule fixed --entropy-coef 0 --seed 3 "$@"
}

ft() {  # Exudyn fine-tune on the CPU cores: ft NAME CHECKPOINT
  python3 -c "import exudyn" || { echo "no exudyn (error above): $1 not started"; return; }
  job "$1" python3 -m transfer.finetune --actuators hydraulic --checkpoint "$2" --workers "${FT_WORKERS:-10}" \
    --num-envs "${FT_ENVS:-80}" --iterations "${FT_ITERS:-240}" ${FT_LR:+--lr "$FT_LR"} --chunk 10 \
    --episodes "${FT_EPISODES:-128}" --out "$R/$1" --no-video --no-progress
}

case "$1" in
  start)
    # a run carried in .device/ckpt/NAME (last.pt + progress.json + metrics.csv) resumes where it stopped
    for d in .device/ckpt/*/; do
      [ -f "$d/last.pt" ] || continue; n=$(basename "$d")
      [ -e "$R/$n/last.pt" ] || { mkdir -p "$R/$n" && cp "$d"/* "$R/$n/" && echo "$n restored from $d"; }
    done
    [ -z "$A8K" ] || cont A8k --num-envs 8192 --lr 5e-5
    [ -z "$A4K" ] || cont A4k64 --num-envs 4096 --num-steps-per-env 64 --lr 3e-5
    [ -z "$ADR" ] || cont ADR --num-envs 4096 --lr 5e-5 --actuator-dr
    [ -z "$DR" ] || cont DR --num-envs 4096 --lr 5e-5 --dr
    [ -z "$CUR" ] || for c in r1+r2+r3 r1r2+r3 r1+r2r3 r1r2r3; do
      job "cur_$c" python3 benchmarks/curriculum_comparison.py --device cuda --configs "$c" --iterations "${CUR_ITERS:-80}" \
        --num-envs "${CUR_ENVS:-2048}" --chunk 20 --runs "$R/curriculum" --json "$R/curriculum/curriculum_$c.json"
    done
    [ -n "$NOFT" ] || ft FT "$SHIPPED"
    ;;
  dart)  # DART clone of the memoryless oracle → PPO (the shipped recipe) → evaluation: dart NAME [train args]
    shift; n=$1; shift
    export ROUNDS=${ROUNDS:-0}; job "$n" bash benchmarks/device/dagger_ppo_gpu.sh "$n" "${PPO_S:-420}" --init-std 0.05 --num-envs 4096 \
      --stage-iterations 400 --chunk 20 --critic-warmup 20 --schedule fixed --lr 5e-5 --entropy-coef 0 --seed 0 "$@"
    ;;
  exeval)  # zero-shot in Exudyn-hydraulic on the episodes of the committed comparisons (128, seed 1, 16 envs)
    python3 -c "import exudyn" || exit 1
    job "exeval_$2" python3 -m transfer.finetune --eval-only --actuators hydraulic --checkpoint "$3" \
      --workers "${EV_WORKERS:-8}" --num-envs 16 --episodes 128 --seed 1 --out "$R/exeval_$2" --no-progress
    ;;
  ft_adr)  # fine-tune the slow-actuator policy as it is now: its best chunk on validation episodes → Exudyn
    python3 -m policies.select --run "$R/ADR" --top 3 --episodes 1024 --seed 4242 --device cuda 2>&1 | grep -E "winner|rror"
    cp "$R/ADR/validated.pt" "$R/adr_ft_start.pt" && cp "$R/ADR/validated.json" "$R/adr_ft_start.json"
    ft FTA "$R/adr_ft_start.pt"
    ;;
  wait)
    end=$(( $(date +%s) + $2 ))
    while [ "$(date +%s)" -lt "$end" ]; do
      sleep $(( end - $(date +%s) < 60 ? end - $(date +%s) : 60 ))
      echo "--- $(date +%T)"; for f in "$J"/*.log; do
        n=$(basename "$f" .log); alive=dead
        kill -0 "$(cat "$J/$n.pid")" 2>/dev/null && alive=up
        printf '%-14s %-4s %s\n' "$n" "$alive" "$(tr '\r' '\n' < "$f" | grep -v -E '^\s*$|^Module ' | tail -1 | cut -c1-150)"
      done
    done
    nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv,noheader
    ;;
  stop)
    shift; for n in "$@"; do [ -f "$J/$n.pid" ] && kill -- -"$(cat "$J/$n.pid")" 2>/dev/null; echo "stopped $n"; done
    ;;
  final)  # stop the PPO runs, choose their checkpoints on validation episodes, report on fresh ones
    bash "$0" stop A8k A4k64 ADR DR; sleep 5
    for n in A8k A4k64 ADR DR; do
      [ -f "$R/$n/last.pt" ] || continue
      python3 -m policies.select --run "$R/$n" --top "${SEL_TOP:-6}" --episodes "${SEL_EPISODES:-4096}" --seed 4242 --device cuda 2>&1 | grep -E "select:|winner|rror"
      python3 -m policies.evaluate --checkpoint "$R/$n/validated.pt" --episodes 1024 --seed 777 --device cuda \
        --json "$R/$n/eval_1024_seed777.json" 2>&1 | grep -E "1024/1024|rror"
    done
    [ -n "$NOGEN" ] && exit 0
    for n in A8k A4k64 ADR DR; do
      [ -f "$R/$n/validated.pt" ] && job "gen_$n" python3 benchmarks/generalization.py --checkpoint "$R/$n/validated.pt" \
        --episodes 1024 --seed 2024 --device cuda --tag "$n" --json "$R/$n/generalization_1024.json"
    done
    [ -f "$R/gen_shipped.json" ] || job gen_shipped python3 benchmarks/generalization.py --checkpoint "$SHIPPED" \
      --episodes 1024 --seed 2024 --device cuda --tag shipped --json "$R/gen_shipped.json"
    ;;
  pack)
    mkdir -p "$OUT"
    tar -czf "$OUT/runs.tar.gz" -C "$R" --exclude='model_*.pt' --exclude='events.*' --exclude='git' \
      --exclude='curriculum/*/*/*.pt' --exclude='*.mp4' . 2>/dev/null
    tar -czf "$OUT/logs.tar.gz" -C "$J" . 2>/dev/null
    ls -la "$OUT"
    ;;
esac
