"""PPO from random weights over several seeds, side by side, each evaluated on the same fresh episodes.

``python benchmarks/ppo_seeds.py --reward-variant grip-release --seeds 0 1 2 --device cuda --runs runs/seeds``

Every seed is one ``python -m policies.train`` process (``--parallel`` of them at a time on the one device) with the
same settings; its run folder is ``RUNS/VARIANT_sSEED``. When a run has finished, the final curriculum stage's best
model is evaluated by ``python -m policies.evaluate`` on ``--eval-episodes`` fresh episodes (``--eval-seed``). The
summary (``--json``, default ``out/ppo_seeds_VARIANT.json``, and a PNG of the curves beside it) has, per seed: the
evaluation (both criteria, intervals, failure reasons), the training curve of both criteria against env steps, and
the env steps and training wall time (collection + learning) until the training episodes' strict success first
reached ``--target-strict``.

Resumable: rerun the same command; finished runs and evaluations are kept, paused runs continue
(``--time-limit-s`` pauses every run at its next chunk after that long). Arguments after ``--`` go to every
``policies.train`` process unchanged (e.g. ``-- --entropy-coef 0.005``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from fidelity.task import REWARD_STAGES, REWARD_VARIANTS
from infra import cli
from infra.cli import CliError
from infra.files import atomic_output, atomic_write_json
from infra.host import emit_json, provenance
from policies.sweep import RunSpec, curve, evaluate_best, first_reaching, read_progress, run_side_by_side

ROOT = Path(__file__).resolve().parents[1]


def run_name(variant: str, seed: int) -> str:
    return f"{variant}_s{seed}"


def specs(args, extra: list[str]) -> list[RunSpec]:
    return [RunSpec(run_name(args.reward_variant, s), (
        "--reward", args.reward, "--reward-variant", args.reward_variant, "--w", str(args.w), "--num-envs",
        str(args.num_envs), "--seed", str(s), "--stage-iterations", *map(str, args.stage_iterations), "--chunk",
        str(args.chunk), *extra)) for s in args.seeds]


def summarize(args) -> dict:
    rows = []
    for seed in args.seeds:
        out = args.runs / run_name(args.reward_variant, seed)
        progress = read_progress(out)
        ev = evaluate_best(out, len(REWARD_STAGES[args.reward]) - 1, args.eval_episodes, args.eval_seed,
                           args.device) if progress and progress.get("done") else None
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
        if axis.get_legend_handles_labels()[0]:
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
    failed = run_side_by_side(specs(args, extra), args.runs, args.device, args.parallel, args.time_limit_s,
                              log=lambda m: print(m, flush=True))
    summary = summarize(args)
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
    sys.exit(cli.run_main(main, resumes=True))
