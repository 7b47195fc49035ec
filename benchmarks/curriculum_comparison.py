"""The paper's curriculum experiment (Fig. 6): reward configurations × weighting factor w × seeds, same budget.

``python benchmarks/curriculum_comparison.py --device cuda --iterations 380 --seeds 0 1 --parallel 4`` trains every
combination of ``--configs`` (default r1+r2+r3, r1r2+r3, r1+r2r3, r1r2r3) and ``--w`` (default 1 5 10) with
``--reward-variant`` (default ``grip-release``: the paper's terms plus r4 for a released log and rg for both jaws on
it, so that the comparison is about loading, not holding) and ``--entropy-coef`` (default 0.005, with which PPO from
random weights grasps and releases on every seed; the paper's 0.001 left seeds that never grasp) for the same number
of PPO iterations (split evenly over each configuration's
curriculum stages), ``--parallel`` runs side by side (:mod:`policies.sweep`), evaluates each finished run's final
stage best model on the same fresh episodes (``--eval-seed``), and writes ``--json`` (default
``out/curriculum_comparison.json``), a Markdown table and heatmap PNGs. Returns are comparable within one w only
(b scales the rewards).

Resumable and mergeable: rerunning continues unfinished runs (``--time-limit-s`` pauses them) and keeps finished
ones; the result lists every cell of the grid as done or pending. ``--merge A.json B.json`` combines result files of
separate machines (a row per run; a run in several files counts once). The ``conclusion`` field ranks the
configurations by their runs' mean strict success with 95 % t-intervals over runs (all w and seeds pooled) and gives
the winner's margin over the runner-up with a Welch interval; it says so while cells are pending.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import stats

from fidelity.task import REWARD_STAGES, REWARD_VARIANTS
from infra import cli
from infra.files import atomic_output, atomic_write_json, atomic_write_text
from infra.host import provenance
from policies.logging import column_mean, metric_rows
from policies.sweep import RunSpec, evaluate_best, read_progress, run_side_by_side

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


def run_name(variant: str, config: str, w: float, seed: int) -> str:
    return f"{variant}/{config}_w{w:g}_s{seed}"


def run_specs(args) -> list[RunSpec]:
    specs = []
    for c in args.configs:
        stages = len(REWARD_STAGES[c])
        per_stage = max(1, args.iterations // stages)
        for w in args.w:
            for seed in args.seeds:
                specs.append(RunSpec(run_name(args.reward_variant, c, w, seed), (
                    "--reward", c, "--reward-variant", args.reward_variant, "--w", str(w), "--num-envs",
                    str(args.num_envs), "--seed", str(seed), "--stage-iterations", *[str(per_stage)] * stages,
                    "--chunk", str(min(args.chunk, per_stage)), "--entropy-coef", str(args.entropy_coef),
                    *(["--start-state-episodes", str(args.start_state_episodes), "--start-state-fraction",
                       str(args.start_state_fraction), "--start-state-phase", args.start_state_phase]
                      if args.start_state_episodes else []))))
    return specs


def run_row(args, config: str, w: float, seed: int) -> dict | None:
    """The result row of a finished run (evaluated once, then read back), None while it is unfinished."""
    out = args.runs / run_name(args.reward_variant, config, w, seed)
    progress = read_progress(out)
    if not progress or not progress.get("done"):
        return None
    ev = evaluate_best(out, len(REWARD_STAGES[config]) - 1, args.episodes, args.eval_seed, args.device)
    if ev is None:
        return None
    return {"config": config, "reward_variant": args.reward_variant, "w": w, "seed": seed,
            "iterations": progress.get("iterations_done"), "env_steps": progress.get("env_steps"),
            **learning_progress(out / "metrics.csv"), "success_rate_paper": ev["success_rate_paper"],
            "success_rate_strict": ev["success_rate_strict"], "ci95_paper": ev["ci95_paper"],
            "ci95_strict": ev["ci95_strict"], "failure_reasons": ev["failure_reasons"],
            "eval_episodes": args.episodes, "eval_seed": args.eval_seed, "wall_time_s": progress.get("wall_time_s")}


def _t_interval(vals: list[float]) -> tuple[float, float] | None:
    if len(vals) < 2:
        return None
    m, se = float(np.mean(vals)), float(np.std(vals, ddof=1) / np.sqrt(len(vals)))
    h = float(stats.t.ppf(0.975, len(vals) - 1)) * se
    return (m - h, m + h)


def conclusion(rows: list[dict], cells_total: int) -> dict:
    """Configurations ranked by the mean strict success of their runs (w and seeds pooled), with 95 % t-intervals
    over runs, and the winner's margin over the runner-up (Welch t-interval)."""
    by_config: dict[str, list[float]] = {}
    for r in rows:
        by_config.setdefault(r["config"], []).append(float(r["success_rate_strict"]))
    ranking = sorted(({"config": c, "runs": len(v), "mean_strict": float(np.mean(v)), "ci95": _t_interval(v)}
                      for c, v in by_config.items()), key=lambda e: -e["mean_strict"])
    out: dict = {"cells_done": len(rows), "cells_total": cells_total, "complete": len(rows) == cells_total,
                 "ranking": ranking}
    if len(ranking) < 2:
        out["text"] = "fewer than two configurations have finished runs: no comparison yet"
        return out
    a, b = by_config[ranking[0]["config"]], by_config[ranking[1]["config"]]
    diff = float(np.mean(a) - np.mean(b))
    interval = None
    if len(a) >= 2 and len(b) >= 2:
        va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
        se = float(np.sqrt(va + vb))
        if se > 0:
            dof = (va + vb) ** 2 / ((va**2 / (len(a) - 1)) + (vb**2 / (len(b) - 1)))
            h = float(stats.t.ppf(0.975, dof)) * se
            interval = (diff - h, diff + h)
        else:
            interval = (diff, diff)
    out["margin_strict"] = {"winner": ranking[0]["config"], "runner_up": ranking[1]["config"], "difference": diff,
                            "ci95": interval}
    first = ranking[0]
    text = (f"{first['config']} leads: mean strict success {first['mean_strict']:.3f} over {first['runs']} runs, "
            f"{diff:+.3f} over {ranking[1]['config']}")
    if interval is None:
        text += " (too few runs for an interval)"
    elif interval[0] > 0:
        text += f" (95 % interval {interval[0]:+.3f} to {interval[1]:+.3f}: ahead)"
    else:
        text += f" (95 % interval {interval[0]:+.3f} to {interval[1]:+.3f} includes 0: not distinguishable)"
    if not out["complete"]:
        text += f"; incomplete: {len(rows)} of {cells_total} cells done"
    out["text"] = text
    return out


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
    return runs / run_name(row.get("reward_variant", "paper"), row["config"], float(row["w"]), row["seed"]) \
        / "metrics.csv"


def check_arguments(args) -> list[dict]:
    """Refuse bad input before any training (:class:`infra.cli.CliError`); returns the ``--merge`` result files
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


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/curriculum_comparison.py", description=__doc__.splitlines()[0])
    p.add_argument("--configs", nargs="+", default=list(REWARD_STAGES), help="reward configurations")
    p.add_argument("--reward-variant", default="grip-release", choices=list(REWARD_VARIANTS),
                   help="terms added to every configuration (policies.train --reward-variant)")
    p.add_argument("--entropy-coef", type=cli.nonnegative_float, default=0.005,
                   help="PPO entropy bonus of every run (policies.train --entropy-coef; the paper: 0.001)")
    p.add_argument("--w", type=cli.positive_float, nargs="+", default=[1.0, 5.0, 10.0], help="weighting factors b")
    p.add_argument("--seeds", type=cli.nonnegative_int, nargs="+", default=[0, 1], help="training seeds")
    p.add_argument("--iterations", type=cli.positive_int, default=380,
                   help="PPO iterations per run (same budget for all; 380 × 8192 envs × 32 steps ≈ 1e8 env steps)")
    p.add_argument("--num-envs", type=cli.positive_int, default=8192, help="training worlds")
    p.add_argument("--episodes", type=cli.positive_int, default=1024, help="evaluation episodes per run")
    p.add_argument("--eval-seed", type=cli.nonnegative_int, default=777, help="seed of the evaluation episodes")
    p.add_argument("--chunk", type=cli.positive_int, default=10, help="iterations between checkpoints")
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"], help="training and evaluation device")
    p.add_argument("--parallel", type=cli.positive_int, default=4, help="training processes side by side")
    p.add_argument("--time-limit-s", type=cli.nonnegative_float, default=0.0,
                   help="pause every run at its next chunk after this long (0: run to the end); rerun to resume")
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
                   help="only combine these result files (of separate machines) into --json, table and heatmaps")
    p.add_argument("--refresh-from-runs", action="store_true",
                   help="with --merge: recompute the training-log columns from each row's run folder under --runs")
    return p


def _key(r: dict) -> tuple:
    return (r["config"], r.get("reward_variant", "paper"), float(r["w"]), int(r["seed"]))


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    with cli.refusing():
        parts = check_arguments(args)
    if args.merge:  # combine result files of separate machines: one row per run
        merged: dict[tuple, dict] = {}
        for part in parts:
            for r in part["rows"]:
                merged[_key(r)] = r
        rows = list(merged.values())
        if args.refresh_from_runs:
            for r in rows:
                r.update(learning_progress(_run_metrics(args.runs, r)))
        cells = {tuple(c) for part in parts for c in part.get("cells_total_keys", [])} | set(merged)
        configs = [c for c in REWARD_STAGES if any(k[0] == c for k in cells)]
        ws = sorted({k[2] for k in cells})
        made = ("command", "commit", "machine")
        result = {**{k: v for k, v in parts[0].items() if k not in ("rows", "cells", "parts", *made)},
                  "parts": [{"file": str(m), **{k: part.get(k) for k in made}} for m, part in zip(args.merge, parts)],
                  **provenance("cpu")}
        result["cells_total_keys"] = sorted(cells)
    else:
        args.runs.mkdir(parents=True, exist_ok=True)
        failed = run_side_by_side(run_specs(args), args.runs, args.device, args.parallel, args.time_limit_s,
                                  log=lambda m: print(m, flush=True))
        cells = {(c, args.reward_variant, float(w), s) for c in args.configs for w in args.w for s in args.seeds}
        rows = [r for c in args.configs for w in args.w for s in args.seeds
                if (r := run_row(args, c, w, s)) is not None]
        configs, ws = args.configs, args.w
        result = {"benchmark": "curriculum_comparison", "reward_variant": args.reward_variant,
                  "entropy_coef": args.entropy_coef,
                  "num_envs": args.num_envs, "iterations_per_run": args.iterations, "device": args.device,
                  "start_states": ({"episodes": args.start_state_episodes, "fraction": args.start_state_fraction,
                                    "phase": args.start_state_phase} if args.start_state_episodes else None),
                  "cells_total_keys": sorted(cells), "failed_runs": failed, **provenance(args.device)}
    done = {_key(r) for r in rows}
    result["cells"] = [{"config": c, "reward_variant": v, "w": w, "seed": s, "done": (c, v, w, s) in done}
                       for c, v, w, s in sorted(cells)]
    result["rows"] = rows
    result["conclusion"] = conclusion(rows, len(cells))
    write_outputs(result, configs, ws, args.json)
    print(result["conclusion"]["text"])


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
                         f"{mean('final_return_scaled', '.3g')} | {mean('train_reach_rate')} | "
                         f"{mean('train_grasp_rate')} |")
    pending = [c for c in result.get("cells", []) if not c["done"]]
    if pending:
        lines += ["", f"Pending ({len(pending)} of {len(result['cells'])} runs): "
                  + ", ".join(f"{c['config']} w {c['w']:g} seed {c['seed']}" for c in pending)]
    if result.get("conclusion"):
        lines += ["", f"Conclusion: {result['conclusion']['text']}"]
    table = "\n".join(lines)
    atomic_write_text(Path(f"{stem}.md"), table + "\n")
    print(table)


if __name__ == "__main__":
    cli.run_main(main)
