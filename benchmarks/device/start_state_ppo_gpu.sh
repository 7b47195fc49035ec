#!/usr/bin/env bash
# On the GPU machine after stage2.sh: PPO from random weights through the paper's curriculum, with a share of the
# training episodes restarted from scripted-oracle states (policies.train --start-state-episodes), RUNS side
# by side on the one GPU; then every run's best final-stage model and its last model are evaluated on 1024 fresh
# paper episodes (seed 777) and the runs are packed into $OUT/NAME.tar.gz. Rerun the same command to resume.
# Usage: bash benchmarks/device/start_state_ppo_gpu.sh NAME TIME_LIMIT_S [extra policies.train args...]
# Env: RUNS (runs side by side, each SEED:PHASE:FRACTION — policies.train --seed/--start-state-phase/
# --start-state-fraction; default "0:grasp:0.3 1:grasp:0.3"), ENVS (per run, default 8192), REWARD (default r1r2+r3),
# W (default 10), STAGES (iterations per stage, default "120 380"), EPISODES (oracle episodes recorded, default 2048),
# EVAL (0: skip the evaluation), DEVICE (cpu for a local dry run). Run folders are named sSEED_PHASE_FRACTION.
set -eo pipefail
name=$1; limit=$2; shift 2
mkdir -p "/tmp/runs/$name" "$OUT"
filt() { grep -v -E "^(Module|\s*$)" | grep -E "$1" | tail -${2:-30} || true; }
pids=(); tags=()
for r in ${RUNS:-0:grasp:0.3 1:grasp:0.3}; do
  IFS=: read -r seed phase frac <<< "$r"; t="s${seed}_${phase}_${frac}"; tags+=("$t")
  python3 -m policies.train --device "${DEVICE:-cuda}" --reward "${REWARD:-r1r2+r3}" --w "${W:-10}" \
    --num-envs "${ENVS:-8192}" --seed "$seed" --stage-iterations ${STAGES:-120 380} --chunk 10 \
    --start-state-episodes "${EPISODES:-2048}" --start-state-phase "$phase" --start-state-fraction "$frac" \
    --time-limit-s "$limit" --out "/tmp/runs/$name/$t" "$@" > "/tmp/runs/$name/$t.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || true; done
for t in "${tags[@]}"; do
  echo "== $t"; filt "curriculum|resumed|paused|Error|error|Traceback|File" 8 < "/tmp/runs/$name/$t.log"
  python3 - "/tmp/runs/$name/$t" <<'PY' || true
import csv, json, sys
run = sys.argv[1]
p = json.load(open(f"{run}/progress.json"))
rows = list(csv.DictReader(open(f"{run}/metrics.csv")))
print("iterations", p.get("iterations_done"), "env_steps %.3g" % p.get("env_steps", 0), "wall %.0f s" % p["wall_time_s"],
      "stage", p["stage"], "done", p.get("done"))
for r in rows[::max(1, len(rows) // 12)] + rows[-1:]:
    g = lambda k: float(r[k]) if r.get(k) not in (None, "") else float("nan")
    print(f"it {r['iteration']:>4} st {r['stage']} paper {g('success_rate_paper'):.3f} strict {g('success_rate_strict'):.3f} "
          f"from-state {g('start_state/success_rate_paper'):.3f} never_grasped {g('outcome/never_grasped'):.3f} "
          f"r1 {g('reward/r1'):.2f} r2 {g('reward/r2'):.2f} std {g('Policy/mean_std'):.2f} fps {g('Perf/total_fps'):.0f}")
PY
done
if [ "${EVAL:-1}" != 0 ]; then
  for t in "${tags[@]}"; do
    run=/tmp/runs/$name/$t
    [ -f "$run/progress.json" ] || continue
    best=$(python3 -c "import json; p=json.load(open('$run/progress.json')); b=p['best']; print(b[max(b, key=int)]['path'])")
    for ck in "$best" last.pt; do
      python3 -m policies.evaluate --checkpoint "$run/$ck" --episodes "${EVAL_EPISODES:-1024}" --device "${DEVICE:-cuda}" \
        --seed 777 --json "$run/eval_${ck%.pt}_1024.json" 2>&1 | filt "evaluate:|success|Error|error" 4
    done
  done
fi
tar -czf "$OUT/$name.tar.gz" -C /tmp/runs --exclude='model_*.pt' --exclude='events.*' --exclude='git' \
  --exclude='start_states_*.pt' "$name"
ls -la "$OUT"
