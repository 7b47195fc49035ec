"""PPO from random weights over several seeds, side by side, each evaluated on the same fresh episodes.

``python benchmarks/ppo_seeds.py --reward-variant grip-release --seeds 0 1 2 --device cuda --runs runs/seeds``

Every seed is one ``python -m policies.train`` process (``--parallel`` of them at a time on the one device) with the
same settings; its run folder is ``RUNS/VARIANT_sSEED``. When a run has finished, the final curriculum stage's best
model is evaluated by ``python -m policies.evaluate`` on ``--eval-episodes`` fresh episodes (``--eval-seed``). The
summary (``--json``, default ``out/ppo_seeds.json``) has, per seed: the evaluation (both criteria, intervals,
failure reasons), the training curve of both criteria against env steps, and the env steps and training wall time
(collection + learning) until the training episodes' strict success first reached ``--target-strict``.

Resumable: rerun the same command; finished runs and evaluations are kept, paused runs continue
(``--time-limit-s`` pauses every run at its next chunk after that long). Arguments after ``--`` go to every
``policies.train`` process unchanged (e.g. ``-- --entropy-coef 0.005``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from fidelity import cli
from fidelity.cli import CliError
from fidelity.files import atomic_output, atomic_write_json
from fidelity.machine import emit_json, provenance
from fidelity.task import REWARD_STAGES, REWARD_VARIANTS
from policies.logging import metric_rows

ROOT = Path(__file__).resolve().parents[1]


def run_name(variant: str, seed: int) -> str:
    return f"{variant}_s{seed}"


def train_command(args, seed: int, out: Path, extra: list[str]) -> list[str]:
    return [sys.executable, "-m", "policies.train", "--reward", args.reward, "--reward-variant", args.reward_variant,
            "--w", str(args.w), "--num-envs", str(args.num_envs), "--device", args.device, "--seed", str(seed),
            "--stage-iterations", *map(str, args.stage_iterations), "--chunk", str(args.chunk),
            *(["--time-limit-s", str(args.time_limit_s)] if args.time_limit_s else []), "--out", str(out), *extra]


def read_progress(out: Path) -> dict | None:
    try:
        return json.loads((out / "progress.json").read_text())
    except (OSError, ValueError):
        return None


def curve(out: Path) -> list[dict]:
    """Per training iteration: env steps, training wall time (collection + learning, s), both success rates."""
    points, wall = [], 0.0
    for r in metric_rows(out / "metrics.csv"):
        wall += sum(float(r.get(k) or 0.0) for k in ("Perf/collection_time", "Perf/learning_time"))

        def num(key):
            v = r.get(key)
            return None if v in (None, "") else float(v)

        points.append({"iteration": int(float(r["iteration"])), "stage": int(float(r.get("stage") or 0)),
                       "env_steps": num("env_steps"), "wall_s": round(wall, 2),
                       "paper": num("success_rate_paper"), "strict": num("success_rate_strict")})
    return points


def first_reaching(points: list[dict], key: str, target: float, window: int = 5) -> dict | None:
    """The first point whose ``window``-iteration running mean of ``key`` reaches ``target`` (training episodes)."""
    vals = []
    for p in points:
        if p[key] is not None:
            vals.append(p[key])
        if len(vals) >= window and sum(vals[-window:]) / window >= target:
            return {"iteration": p["iteration"], "env_steps": p["env_steps"], "wall_s": p["wall_s"]}
    return None


def evaluate(args, out: Path, progress: dict) -> dict | None:
    """Evaluate the run's final-stage best model (kept when its JSON exists). None if the run has none."""
    last_stage = str(len(REWARD_STAGES[args.reward]) - 1)
    best = progress.get("best", {}).get(last_stage)
    if best is None:
        return None
    path = out / f"eval_{Path(best['path']).stem}_{args.eval_episodes}_seed{args.eval_seed}.json"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "policies.evaluate", "--checkpoint", str(out / best["path"]),
                        "--episodes", str(args.eval_episodes), "--seed", str(args.eval_seed), "--device",
                        args.device, "--json", str(path)], check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    result = json.loads(path.read_text())
    return {"file": path.name, "checkpoint": best["path"], "checkpoint_iteration": best["iteration"],
            **{k: result[k] for k in ("success_rate_paper", "success_rate_strict", "ci95_paper", "ci95_strict",
                                      "failure_reasons", "nan_resets", "mean_time_to_success_s")}}


def summarize(args, seeds_done: dict) -> dict:
    rows = []
    for seed, (out, progress, ev) in seeds_done.items():
        points = curve(out)
        rows.append({"seed": seed, "run": out.name, "finished": bool(progress and progress.get("done")),
                     "env_steps": (progress or {}).get("env_steps"),
                     "wall_time_s": (progress or {}).get("wall_time_s"),
                     "to_target_strict": first_reaching(points, "strict", args.target_strict),
                     "evaluation": ev, "curve": points})
    evals = [r["evaluation"] for r in rows if r["evaluation"]]
    passed = [e for e in evals
              if e["success_rate_paper"] >= args.goal_paper and e["success_rate_strict"] >= args.goal_strict]
    return {"reward": args.reward, "reward_variant": args.reward_variant, "w": args.w, "num_envs": args.num_envs,
            "stage_iterations": args.stage_iterations, "eval_episodes": args.eval_episodes, "eval_seed": args.eval_seed,
            "goal": {"paper": args.goal_paper, "strict": args.goal_strict},
            "seeds_meeting_goal": f"{len(passed)} of {len(rows)}", "seeds": rows, **provenance(args.device)}


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for row in summary["seeds"]:
        pts = [p for p in row["curve"] if p["env_steps"] is not None]
        for axis, key in zip(ax, ("paper", "strict")):
            xy = [(p["env_steps"], p[key]) for p in pts if p[key] is not None]
            if xy:
                axis.plot(*zip(*xy), label=f"seed {row['seed']}")
    for axis, key in zip(ax, ("paper criterion", "strict criterion")):
        axis.set_title(f"training episodes, {key}")
        axis.set_xlabel("environment steps")
        axis.grid(alpha=0.3)
        axis.legend(loc="lower right")
    ax[0].set_ylabel("success rate")
    ax[0].set_ylim(0, 1)
    fig.suptitle(f"PPO from random weights, {summary['reward']} / {summary['reward_variant']}, w {summary['w']:g}")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/ppo_seeds.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=cli.nonnegative_int, nargs="+", default=[0, 1, 2])
    p.add_argument("--reward", default="r1r2+r3", choices=list(REWARD_STAGES))
    p.add_argument("--reward-variant", default="grip-release", choices=list(REWARD_VARIANTS))
    p.add_argument("--w", type=cli.positive_float, default=10.0)
    p.add_argument("--num-envs", type=cli.positive_int, default=8192)
    p.add_argument("--stage-iterations", type=cli.positive_int, nargs="+", default=[120, 250])
    p.add_argument("--chunk", type=cli.positive_int, default=10)
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--parallel", type=cli.positive_int, default=3, help="training processes at a time")
    p.add_argument("--time-limit-s", type=cli.nonnegative_float, default=0.0,
                   help="pause every run at its next chunk after this long (0: run to the end)")
    p.add_argument("--runs", type=Path, default=ROOT / "out" / "ppo_seeds", help="folder of the run folders")
    p.add_argument("--eval-episodes", type=cli.positive_int, default=1024)
    p.add_argument("--eval-seed", type=cli.nonnegative_int, default=777)
    p.add_argument("--target-strict", type=cli.float_in(0.0, 1.0), default=0.9,
                   help="training strict success whose first crossing is reported (env steps, wall time)")
    p.add_argument("--goal-paper", type=cli.float_in(0.0, 1.0), default=0.94)
    p.add_argument("--goal-strict", type=cli.float_in(0.0, 1.0), default=0.90)
    p.add_argument("--json", type=Path, default=None, help="summary (default out/ppo_seeds_VARIANT.json)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    args = build_parser().parse_args(own)
    json_path = args.json or ROOT / "out" / f"ppo_seeds_{args.reward_variant}.json"
    with cli.refusing():
        if len(set(args.seeds)) != len(args.seeds):
            raise CliError(f"--seeds repeats a seed: {args.seeds}")
        if len(args.stage_iterations) not in (1, len(REWARD_STAGES[args.reward])):
            raise CliError(f"--stage-iterations needs 1 or {len(REWARD_STAGES[args.reward])} values for "
                           f"{args.reward!r}")
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_dir(args.runs, "--runs")
        cli.refuse_unwritable_file(json_path, "--json")
    args.runs.mkdir(parents=True, exist_ok=True)
    outs = {s: args.runs / run_name(args.reward_variant, s) for s in args.seeds}
    pending = [s for s in args.seeds if not (read_progress(outs[s]) or {}).get("done")]
    running: dict[int, subprocess.Popen] = {}
    failed = []
    t0 = time.time()
    while pending or running:
        while pending and len(running) < args.parallel:
            s = pending.pop(0)
            log = open(args.runs / f"{outs[s].name}.log", "a")
            running[s] = subprocess.Popen(train_command(args, s, outs[s], extra), stdout=log,
                                          stderr=subprocess.STDOUT, cwd=ROOT)
            print(f"seed {s}: training ({outs[s]})", flush=True)
        time.sleep(5)
        for s, proc in list(running.items()):
            if proc.poll() is not None:
                del running[s]
                state = "finished" if (read_progress(outs[s]) or {}).get("done") else f"stopped (exit {proc.returncode})"
                print(f"seed {s}: {state} after {time.time() - t0:.0f} s", flush=True)
                if proc.returncode:
                    failed.append(s)
    results = {}
    for s in args.seeds:
        progress = read_progress(outs[s])
        ev = evaluate(args, outs[s], progress) if progress and progress.get("done") else None
        results[s] = (outs[s], progress, ev)
    summary = summarize(args, results)
    emit_json({k: v for k, v in summary.items() if k != "seeds"}
              | {"seeds": [{k: v for k, v in r.items() if k != "curve"} for r in summary["seeds"]]})
    json_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(json_path, summary)
    plot(summary, json_path.with_suffix(".png"))
    print(f"wrote {json_path} and {json_path.with_suffix('.png')}")
    if failed:
        print(f"error: training of seed(s) {failed} failed; see {args.runs}/*.log", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
