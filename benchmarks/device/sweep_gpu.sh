#!/usr/bin/env bash
# On the GPU machine after `. benchmarks/device/stage2.sh`: training sweeps (benchmarks/ppo_seeds.py,
# benchmarks/curriculum_comparison.py) as detached jobs (setsid) that keep running between calls while the machine
# stays warm. Every job is resumable: `start` again continues it, also on a fresh machine from a carried
# .device/ckpt/NAME.*.tar.gz (what `pack` brought back: one archive per run folder, each under the 16 MiB a command's
# files may have to come back).
#   bash benchmarks/device/sweep_gpu.sh start NAME ppo_seeds|curriculum_comparison [script args...]
#   bash benchmarks/device/sweep_gpu.sh start NAME train [policies.train args...]   one run, folder NAME/run
#   bash benchmarks/device/sweep_gpu.sh wait SECONDS      progress every minute; ends early once no job runs
#   bash benchmarks/device/sweep_gpu.sh pack NAME...      $OUT/NAME.RUN.tar.gz per run folder (its last and best
#                                                          checkpoints, progress, metrics, evaluation, log, the
#                                                          sweep's summary; no chunk checkpoints), the kernel cache
#   bash benchmarks/device/sweep_gpu.sh stop NAME...
set -o pipefail
python3 -c "import rsl_rl, mujoco_warp" 2>/dev/null || { echo "sweep_gpu.sh: source benchmarks/device/stage2.sh first"; exit 2; }
J=/tmp/jobs; R=/tmp/runs; mkdir -p "$J" "$R" "${OUT:-/tmp/out}"
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=2 MKL_NUM_THREADS=2
verb=$1; shift
case "$verb" in
  start)
    name=$1; script=$2; shift 2
    case "$script" in ppo_seeds|curriculum_comparison|train) ;; *) echo "sweep_gpu.sh: unknown sweep $script"; exit 2 ;; esac
    if [ -f "$J/$name.pid" ] && kill -0 "$(cat "$J/$name.pid")" 2>/dev/null; then echo "$name running"; exit 0; fi
    if [ ! -d "$R/$name" ]; then
      for part in .device/ckpt/"$name".*tar.gz; do
        [ -f "$part" ] && tar -xzf "$part" -C "$R" && echo "$name: restored $part"
      done
    fi
    if [ "$script" = train ]; then  # rerunning the same command resumes the run (policies.train --out)
      mkdir -p "$R/$name"
      setsid nohup python3 -m policies.train --device cuda --out "$R/$name/run" "$@" >>"$J/$name.log" 2>&1 < /dev/null &
    else
      setsid nohup python3 "benchmarks/$script.py" --device cuda --runs "$R/$name" --json "$R/$name/summary.json" "$@" \
        >>"$J/$name.log" 2>&1 < /dev/null &
    fi
    echo $! >"$J/$name.pid"; echo "$name started (pid $!)"
    ;;
  wait)
    end=$(( $(date +%s) + $1 ))
    while [ "$(date +%s)" -lt "$end" ]; do
      sleep $(( end - $(date +%s) < 60 ? end - $(date +%s) : 60 ))
      echo "--- $(date +%T) $(nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv,noheader)"
      alive=0
      for f in "$J"/*.pid; do kill -0 "$(cat "$f")" 2>/dev/null && alive=$((alive + 1)); done
      for m in "$R"/*/*/metrics.csv "$R"/*/*/*/metrics.csv; do
        [ -f "$m" ] || continue
        python3 - "$m" <<'PY' || true
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
if rows:
    r = rows[-1]
    g = lambda k: r.get(k) or "-"
    f = lambda k: f"{float(r[k]):.3f}" if r.get(k) else "  -  "
    run = "/".join(sys.argv[1].split("/")[-3:-1])
    print(f"{run:32s} it {g('iteration'):>4} st {g('stage')} paper {f('success_rate_paper')} strict "
          f"{f('success_rate_strict')} grasp0 {f('outcome/never_grasped')} notrel {f('outcome/not_released')} "
          f"fps {g('Perf/total_fps')}")
PY
      done
      [ "$alive" -eq 0 ] && { echo "no job running"; break; }
    done
    true  # a wait that ran its full time succeeded (the last test above must not become the exit status)
    ;;
  pack)
    # At most 8 files come back from a command: one archive per run (its log and its sweep's summary inside), then
    # the kernel cache if a place is left.
    n=0
    for name in "$@"; do
      [ -d "$R/$name" ] || continue
      [ -f "$J/$name.log" ] && cp "$J/$name.log" "$R/$name/job.log"
      for run in "$R/$name"/*/; do  # one archive per run: each must come back on its own (size limit per file)
        run=$(basename "$run")
        extra=$(cd "$R" && ls -d "$name/$run.log" "$name"/summary.* "$name/job.log" 2>/dev/null)
        tar -czf "$OUT/$name.$run.tar.gz" -C "$R" --exclude='model_*.pt' --exclude='events.*' --exclude='git' \
          --exclude='last_previous.pt' --exclude='start_states_*.pt' "$name/$run" $extra
        n=$((n + 1))
      done
    done
    [ "$n" -gt 7 ] && echo "sweep_gpu.sh: $n run archives; at most 8 files come back from a command: pack fewer"
    [ "$n" -lt 8 ] && [ -d /root/.cache/warp ] && tar -czf "$OUT/warpcache.tar.gz" -C /root/.cache warp  # if < 16 MiB
    ls -la "$OUT"
    ;;
  stop)
    for name in "$@"; do [ -f "$J/$name.pid" ] && kill -- -"$(cat "$J/$name.pid")" 2>/dev/null; echo "stopped $name"; done
    ;;
  *) echo "usage: sweep_gpu.sh start|wait|pack|stop ..."; exit 2 ;;
esac
