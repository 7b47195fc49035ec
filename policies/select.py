"""Pick a run's deployed checkpoint on held-out validation episodes instead of the noisy training success.

``python -m policies.select --run runs/ppo --top 8 --episodes 4096 --seed 4242 --device cuda``

During PPO the best model of a stage is the chunk with the highest *training* success (stochastic actions, ≈ 100
episodes per chunk for 4096 envs, a few points of noise). This ranks the run's chunk checkpoints (``model_N.pt`` written
by rsl-rl at every chunk, plus ``best_stage*.pt`` and ``last.pt``) by their chunk's training success, evaluates the
``--top`` of them with the deterministic policy on ``--episodes`` validation episodes of seed ``--seed``, and copies the
winner to ``<run>/validated.pt`` (+ ``validated.json``) with every result in ``<run>/selection.json``.
Report the winner on *other* (fresh) episodes: the validation score of the winner is biased upwards by the choice.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from infra import cli
from infra.cli import CliError
from infra.files import atomic_copy, atomic_write_json
from infra.host import provenance
from policies import evaluate as ev
from policies.checkpoint import CheckpointError, meta_path, read_meta, state_digest, validate_checkpoint
from policies.config import PPOConfig
from policies.logging import column_mean, metric_rows


def run_meta(run: Path) -> dict:
    """The run's training metadata (``last.json``: PPO settings, layout); model_N.pt of the same run share it."""
    return read_meta(run / "last.pt")


def chunk_scores(run: Path, key: str = "success_rate_paper") -> dict[int, float]:
    """Mean training ``key`` of the chunk that ends at each saved iteration (from ``metrics.csv``)."""
    rows = metric_rows(run / "metrics.csv")
    by_it = {int(float(r["iteration"])): r for r in rows}
    chunk = int(run_meta(run).get("ppo", {}).get("save_interval", PPOConfig.save_interval))
    scores = {}
    for it in by_it:
        window = [by_it[i] for i in range(max(0, it - chunk + 1), it + 1) if i in by_it]
        score = column_mean(window, key)
        if score is not None:
            scores[it] = score
    return scores


def candidates(run: Path, top: int, min_iteration: int = 0) -> list[tuple[Path, int | None, float | None]]:
    """The ``top`` chunk checkpoints by training score (distinct iterations), plus best_stage*/last if present."""
    scores = chunk_scores(run)
    chunks = []
    for p in run.glob("model_*.pt"):
        m = re.fullmatch(r"model_(\d+)\.pt", p.name)
        if m and int(m.group(1)) >= min_iteration:
            it = int(m.group(1))
            chunks.append((p, it, scores.get(it)))
    chunks.sort(key=lambda c: -1e9 if c[2] is None else c[2], reverse=True)
    out = chunks[:top]
    for name in sorted(run.glob("best_stage*.pt")) + [run / "last.pt"]:
        if name.exists():
            meta = read_meta(name)
            out.append((name, meta.get("iteration"), meta.get("score")))
    return out


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python -m policies.select", description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True, help="a policies.train output folder")
    p.add_argument("--top", type=cli.positive_int, default=8,
                   help="chunk checkpoints to validate (by training success)")
    p.add_argument("--min-iteration", type=cli.nonnegative_int, default=0,
                   help="ignore chunk checkpoints before this iteration")
    p.add_argument("--episodes", type=cli.positive_int, default=4096)
    p.add_argument("--seed", type=cli.nonnegative_int, default=4242,
                   help="validation seed (use another one for the final report)")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=cli.positive_int, default=None)
    cli.add_verbose(p)
    args = p.parse_args(argv)

    unique, seen = [], {}
    with cli.refusing(CheckpointError):  # every candidate readable and of this task's layout before any evaluation
        if not (args.run / "metrics.csv").exists() or not (args.run / "last.pt").exists():
            raise CliError(f"{args.run} is not a policies.train run (needs metrics.csv and last.pt)")
        cli.refuse_unwritable_dir(args.run, "--run")
        cli.refuse_missing_cuda(args.device)
        shared_meta = run_meta(args.run)
        for path, it, score in candidates(args.run, args.top, args.min_iteration):
            data = validate_checkpoint(path)
            digest = state_digest(data["actor_state_dict"])
            if digest in seen:  # e.g. best_stage1.pt is a copy of a chunk checkpoint: evaluate the weights once
                print(f"select: {path.name} has the weights of {seen[digest]}; skipped", file=sys.stderr)
                continue
            seen[digest] = path.name
            unique.append((path, it, score))
    scen = ev.build_parser().parse_args([])
    results = []
    for path, it, train_score in unique:
        if not meta_path(path).exists():  # rsl-rl's model_N.pt: same run, same network and PPO settings as last.pt
            atomic_write_json(meta_path(path), {**shared_meta, "iteration": it})
        r = ev.evaluate(path, args.episodes, args.seed, args.device, scen, args.num_envs, progress=False)
        results.append({"checkpoint": path.name, "iteration": it, "train_score": train_score,
                        "success_rate_paper": r["success_rate_paper"], "success_rate_strict": r["success_rate_strict"],
                        "ci95_paper": r["ci95_paper"]})
        print(f"select: {path.name:>18} it {it}  train {train_score if train_score is None else round(train_score, 3)}"
              f"  validation paper {r['success_rate_paper']:.4f} strict {r['success_rate_strict']:.4f}",
              file=sys.stderr)
    win = max(results, key=lambda r: (r["success_rate_paper"], r["success_rate_strict"]))
    src = args.run / win["checkpoint"]
    meta = read_meta(src)
    meta["validation"] = {"episodes": args.episodes, "seed": args.seed, "device": args.device, **win}
    atomic_copy(src, args.run / "validated.pt")
    atomic_write_json(meta_path(args.run / "validated.pt"), meta)

    summary = {"run": str(args.run), "episodes": args.episodes, "seed": args.seed, "winner": win,
               "results": results, **provenance(args.device)}
    atomic_write_json(args.run / "selection.json", summary)
    print(json.dumps({"winner": win}))


if __name__ == "__main__":
    main()
