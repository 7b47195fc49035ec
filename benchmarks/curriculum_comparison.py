"""The paper's curriculum experiment (Fig. 6): reward configurations × weighting factor w × seeds, same budget.

``python benchmarks/curriculum_comparison.py --device cuda --iterations 300 --seeds 0 1`` trains every combination of
``--configs`` (default r1+r2+r3, r1r2+r3, r1+r2r3, r1r2r3) and ``--w`` (default 1 5 10) for the same number of PPO
iterations (split evenly over each configuration's curriculum stages), evaluates the final stage's best model on
fresh episodes, and writes ``--json`` (default ``out/curriculum_comparison.json``), a Markdown table and heatmap PNGs of
the final return and success. Returns are comparable within one w only (b scales the rewards).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from fidelity import cli
from fidelity.files import atomic_output, atomic_write_json, atomic_write_text
from fidelity.machine import machine_info
from fidelity.task import REWARD_STAGES
from policies import evaluate as ev
from policies import train as tr
from policies.logging import column_mean, metric_rows

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


def run_one(config: str, w: float, seed: int, args, out_root: Path) -> dict:
    stages = len(REWARD_STAGES[config])
    per_stage = max(1, args.iterations // stages)
    out = out_root / f"{config}_w{w:g}_s{seed}"
    targs = tr.build_parser().parse_args([
        "--reward", config, "--w", str(w), "--num-envs", str(args.num_envs), "--device", args.device,
        "--seed", str(seed), "--out", str(out), "--stage-iterations", *[str(per_stage)] * stages,
        "--chunk", str(min(args.chunk, per_stage)),
        *(["--start-state-episodes", str(args.start_state_episodes), "--start-state-fraction",
           str(args.start_state_fraction), "--start-state-phase", args.start_state_phase]
          if args.start_state_episodes else [])])
    t0 = time.time()
    progress = tr.train(targs)
    best = progress["best"][str(stages - 1)]
    ckpt = out / best["path"]
    eargs = ev.build_parser().parse_args([])
    result = ev.evaluate(ckpt, args.episodes, 1000 + seed, args.device, eargs, progress=False)
    return {"config": config, "w": w, "seed": seed, "iterations": per_stage * stages,
            "env_steps": progress.get("env_steps"), **learning_progress(out / "metrics.csv"),
            "success_rate_paper": result["success_rate_paper"], "success_rate_strict": result["success_rate_strict"],
            "ci95_paper": result["ci95_paper"], "wall_time_s": time.time() - t0}


def learning_progress(metrics_csv: Path) -> dict:
    """How far a run got, from its training log (mean over the last 10 % of iterations, final stage).

    With a budget far below the paper's, success is 0 everywhere; the share of training episodes that reached the
    log (tool point within ``reach_distance_m`` once) and that grasped it (both jaws, lifted) still tell the
    configurations apart. Outcomes are exclusive, so reach = 1 − never_reached and grasp = reach − never_grasped −
    pushed_out_of_reach (a log pushed away ungrasped after it was reached).
    """
    rows = metric_rows(metrics_csv)
    last = rows[-max(1, len(rows) // 10):]
    mean = lambda k: column_mean(last, k)  # noqa: E731
    never_reached, never_grasped, pushed = (mean(f"outcome/{k}") for k in
                                            ("never_reached", "never_grasped", "pushed_out_of_reach"))
    reach = None if never_reached is None else 1.0 - never_reached
    grasp = None if None in (reach, never_grasped, pushed) else reach - never_grasped - pushed
    return {"final_return_scaled": mean("Train/mean_reward"), "train_reach_rate": reach,
            "train_grasp_rate": grasp, "train_a_l": mean("a_l")}


def heatmap(rows: list[dict], configs: list[str], ws: list[float], key: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.full((len(configs), len(ws)), np.nan)
    for i, c in enumerate(configs):
        for j, w in enumerate(ws):
            vals = [r[key] for r in rows if r["config"] == c and r["w"] == w and r.get(key) is not None]
            if vals:
                grid[i, j] = float(np.mean(vals))
    fig, ax = plt.subplots(figsize=(5, 4))
    im = ax.imshow(grid, cmap="viridis")
    ax.set_xticks(range(len(ws)), [f"w={w:g}" for w in ws])
    ax.set_yticks(range(len(configs)), configs)
    for i in range(len(configs)):
        for j in range(len(ws)):
            if not np.isnan(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", color="w")
    ax.set_title(key)
    fig.colorbar(im)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _run_metrics(runs: Path, row: dict) -> Path:
    """The training log of a result row's run under ``runs``."""
    return runs / f"{row['config']}_w{float(row['w']):g}_s{row['seed']}" / "metrics.csv"


def check_arguments(args) -> list[dict]:
    """Refuse bad input before any training (:class:`fidelity.cli.CliError`); returns the ``--merge`` result files
    read (empty without ``--merge``)."""
    unknown = [c for c in args.configs if c not in REWARD_STAGES]
    if unknown:
        raise cli.CliError(f"unknown reward configuration {unknown[0]!r} (known: {', '.join(REWARD_STAGES)})")
    for flag, values in (("--configs", args.configs), ("--w", args.w), ("--seeds", args.seeds)):
        if len(set(values)) != len(values):
            raise cli.CliError(f"{flag} repeats a value: {' '.join(map(str, values))}")
    if args.refresh_from_runs and not args.merge:
        raise cli.CliError("--refresh-from-runs recomputes the rows of --merge files: pass --merge JSON ...")
    cli.refuse_unwritable_file(args.json, "--json")  # the table and heatmaps go beside it
    if not args.merge:
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_dir(args.runs, "--runs")
        return []
    parts = []
    for m in args.merge:
        try:
            part = json.loads(m.read_text())
        except (OSError, ValueError) as exc:
            raise cli.CliError(f"--merge {m}: cannot read a result file ({' '.join(str(exc).split())})") from None
        if not isinstance(part, dict) or not isinstance(part.get("rows"), list):
            raise cli.CliError(f"--merge {m}: not a curriculum_comparison result (no 'rows' list)")
        parts.append(part)
    if args.refresh_from_runs:
        for part in parts:
            for r in part["rows"]:
                csv_path = _run_metrics(args.runs, r)
                if not csv_path.exists():
                    raise cli.CliError(f"--refresh-from-runs: {csv_path} does not exist")
    return parts


def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python benchmarks/curriculum_comparison.py", description=__doc__.splitlines()[0])
    p.add_argument("--configs", nargs="+", default=list(REWARD_STAGES), help="reward configurations")
    p.add_argument("--w", type=cli.positive_float, nargs="+", default=[1.0, 5.0, 10.0], help="weighting factors b")
    p.add_argument("--seeds", type=cli.nonnegative_int, nargs="+", default=[0, 1], help="training seeds")
    p.add_argument("--iterations", type=cli.positive_int, default=300,
                   help="PPO iterations per run (same budget for all)")
    p.add_argument("--num-envs", type=cli.positive_int, default=4096, help="training worlds")
    p.add_argument("--episodes", type=cli.positive_int, default=1024, help="evaluation episodes per run")
    p.add_argument("--chunk", type=cli.positive_int, default=25, help="iterations between checkpoints")
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"], help="training and evaluation device")
    p.add_argument("--start-state-episodes", type=cli.nonnegative_int, default=0,
                   help="every run restarts a share of its episodes from scripted-oracle states (policies.train "
                        "--start-state-episodes; 0 = the paper's resets only)")
    p.add_argument("--start-state-fraction", type=cli.float_in(0.0, 1.0, low_open=True), default=0.3,
                   help="see policies.train")
    p.add_argument("--start-state-phase", choices=["grasp", "all"], default="grasp", help="see policies.train")
    p.add_argument("--runs", type=Path, default=ROOT / "runs" / "curriculum", help="training run folders")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "curriculum_comparison.json",
                   help="result file; the table and heatmaps are written beside it")
    p.add_argument("--merge", type=Path, nargs="+", default=None, metavar="JSON",
                   help="only combine these result files (one per parallel process) into --json, table and heatmaps")
    p.add_argument("--refresh-from-runs", action="store_true",
                   help="with --merge: recompute the training-log columns from each row's run folder under --runs")
    args = p.parse_args(argv)
    with cli.refusing():
        parts = check_arguments(args)
    if args.merge:  # combine per-process result files (configurations trained in parallel processes)
        rows = [r for part in parts for r in part["rows"]]
        if args.refresh_from_runs:
            for r in rows:
                r.update(learning_progress(_run_metrics(args.runs, r)))
        configs = [c for c in REWARD_STAGES if any(r["config"] == c for r in rows)]
        ws = sorted({float(r["w"]) for r in rows})
        result = {**{k: v for k, v in parts[0].items() if k != "rows"}, "rows": rows,
                  "merged_from": [str(m) for m in args.merge]}
    else:
        rows = [run_one(c, w, s, args, args.runs) for c in args.configs for w in args.w for s in args.seeds]
        configs, ws = args.configs, args.w
        result = {"benchmark": "curriculum_comparison", "machine": machine_info(args.device),
                  "num_envs": args.num_envs, "iterations_per_run": args.iterations,
                  "start_states": ({"episodes": args.start_state_episodes, "fraction": args.start_state_fraction,
                                    "phase": args.start_state_phase} if args.start_state_episodes else None),
                  "env_steps_per_run": rows[0]["env_steps"] if rows else None, "rows": rows}
    write_outputs(result, configs, ws, args.json)


def write_outputs(result: dict, configs: list[str], ws: list[float], json_path: Path) -> None:
    """The JSON, the three heatmaps (success, final return, training grasp rate) and the Markdown table."""
    rows = result["rows"]
    json_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(json_path, result)
    stem = json_path.with_suffix("")
    heatmap(rows, configs, ws, "success_rate_paper", Path(f"{stem}_success.png"))
    heatmap(rows, configs, ws, "final_return_scaled", Path(f"{stem}_return.png"))
    heatmap(rows, configs, ws, "train_grasp_rate", Path(f"{stem}_grasp.png"))
    lines = ["| configuration | w | seeds | success (paper) | success (strict) | final return (scaled) "
             "| reached (train) | grasped (train) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in configs:
        for w in ws:
            rs = [r for r in rows if r["config"] == c and float(r["w"]) == float(w)]
            if not rs:
                continue
            def mean(k: str, fmt: str = ".3f") -> str:
                vals = [r[k] for r in rs if r.get(k) is not None]
                return format(sum(vals) / len(vals), fmt) if vals else "—"

            lines.append(f"| {c} | {w:g} | {len(rs)} | {mean('success_rate_paper')} | {mean('success_rate_strict')} | "
                         f"{mean('final_return_scaled', '.3g')} | {mean('train_reach_rate')} | {mean('train_grasp_rate')} |")
    table = "\n".join(lines)
    atomic_write_text(Path(f"{stem}.md"), table + "\n")
    print(table)


if __name__ == "__main__":
    cli.run_main(main)
