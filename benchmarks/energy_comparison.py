"""Energy and wear of policies on the same seeded episodes of the Exudyn hydraulic model.

``python benchmarks/energy_comparison.py --checkpoints REFERENCE OTHER [...] --episodes 256 --workers 2``

Every checkpoint plays the same seeded episodes (``--seed``, ``--num-envs`` worlds per batch) in Exudyn with the
model hydraulics through :func:`fidelity.episodes.run_episodes`.
Per policy: success by both criteria, mean cycle time (time to the paper success), pump energy per loaded log with
its bootstrap 95 % interval, relief arrivals and pressure cycles (rainflow, range above 5 MPa, all twelve
chambers) per loaded log, peak pressure. Each further policy is compared with the first (the reference): the energy
saving, the relief and cycle reductions and the success difference in points, and whether they meet ``--goal-*``
(defaults: energy ≥ 30 % lower at success within 2 points, relief arrivals and pressure cycles ≥ 50 % fewer).
Writes ``--json`` (default ``out/energy_comparison.json``) and a Markdown table beside it; an existing result is
kept unless ``--force`` is given.
"""

from __future__ import annotations

import sys
from pathlib import Path

from fidelity.episodes import run_episodes
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.machine import add_machine, load_machine, machine_from_args
from infra import cli
from infra.files import atomic_write_json, atomic_write_text
from infra.host import emit_json, provenance
from policies.checkpoint import CheckpointError, check_machine, read_meta, validate_checkpoint
from policies.evaluate import load_policy
from transfer.finetune import MAX_WORLDS_PER_WORKER, task_config

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/energy_comparison.py", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoints", type=Path, nargs="+", default=[],
                   help="policies (at least two); the first is the reference the others are compared with")
    p.add_argument("--episodes", type=cli.positive_int, default=256, help="episodes per policy")
    p.add_argument("--seed", type=cli.nonnegative_int, default=0, help="episode seed (the same for every policy)")
    p.add_argument("--num-envs", type=cli.positive_int, default=16, help="Exudyn worlds per batch")
    p.add_argument("--workers", type=cli.nonnegative_int, default=2, help="Exudyn worker processes (0: this one)")
    p.add_argument("--goal-energy", type=cli.float_in(0.0, 1.0), default=0.30,
                   help="share of the reference's energy per loaded log a policy has to save")
    p.add_argument("--goal-success-points", type=cli.nonnegative_float, default=2.0,
                   help="percentage points of success (both criteria) a policy may lose against the reference")
    p.add_argument("--goal-relief", type=cli.float_in(0.0, 1.0), default=0.50,
                   help="share of the reference's relief arrivals per loaded log a policy has to avoid")
    p.add_argument("--goal-cycles", type=cli.float_in(0.0, 1.0), default=0.50,
                   help="share of the reference's pressure cycles per loaded log a policy has to avoid")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "energy_comparison.json",
                   help="result JSON; the .md table is written beside it")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json result (and its .md)")
    add_machine(p)
    return p


def check_arguments(args) -> None:
    """Flags, checkpoints and the output before any work (raises CliError)."""
    if len(args.checkpoints) < 2:
        raise cli.CliError("--checkpoints needs a reference and at least one policy to compare with it")
    if args.num_envs > args.episodes:
        raise cli.CliError(f"--num-envs {args.num_envs} is more than --episodes {args.episodes}")
    if args.workers and args.num_envs > MAX_WORLDS_PER_WORKER * args.workers:
        raise cli.CliError(f"--num-envs {args.num_envs} is more than {args.workers} worker(s) can hold "
                           f"({MAX_WORLDS_PER_WORKER} worlds each); raise --workers or lower --num-envs")
    machine = machine_from_args(args)
    for ck in args.checkpoints:
        try:
            validate_checkpoint(ck)
            check_machine(ck, machine.identity(), warn=lambda m: print(m, file=sys.stderr))
        except CheckpointError as exc:
            raise cli.CliError(str(exc)) from None
    if args.json.exists() and not args.force:
        raise cli.CliError(f"{args.json} exists; pass --force to overwrite it")
    cli.refuse_unwritable_file(args.json, "--json")


def total(per_function: dict | None) -> float | None:
    return None if per_function is None else float(sum(per_function.values()))


def summarize(m: dict) -> dict:
    """The comparison's numbers of one policy's result schema."""
    return {"success_rate_paper": m["success_rate_paper"], "success_rate_strict": m["success_rate_strict"],
            "ci95_paper": m["ci95_paper"], "ci95_strict": m["ci95_strict"],
            "mean_time_to_success_s": m["mean_time_to_success_s"], "loaded_logs": m["loaded_logs"],
            "energy_per_loaded_log_j": m["hydraulic_energy_per_loaded_log_j"],
            "ci95_energy_per_loaded_log_j": m["ci95_hydraulic_energy_per_loaded_log_j"],
            "relief_arrivals_per_loaded_log": total(m["relief_arrivals_per_loaded_log"]),
            "pressure_cycles_per_loaded_log": m["pressure_cycles_per_loaded_log_total"],
            "peak_pressure_max_pa": m["peak_pressure_max_pa"], "failure_reasons": m["failure_reasons"],
            "solver_failures": m["solver_failures"]}


def reduction(ref: float | None, other: float | None) -> float | None:
    """1 − other / ref (the share saved), None where either is unknown or the reference is 0."""
    return None if ref in (None, 0) or other is None else 1.0 - other / ref


def compare_with(ref: dict, other: dict, args) -> dict:
    """The other policy against the reference: savings, success difference (points) and the goals met."""
    saved = {"energy": reduction(ref["energy_per_loaded_log_j"], other["energy_per_loaded_log_j"]),
             "relief": reduction(ref["relief_arrivals_per_loaded_log"], other["relief_arrivals_per_loaded_log"]),
             "cycles": reduction(ref["pressure_cycles_per_loaded_log"], other["pressure_cycles_per_loaded_log"])}
    points = {k: 100.0 * (other[f"success_rate_{k}"] - ref[f"success_rate_{k}"]) for k in ("paper", "strict")}
    within = all(p >= -args.goal_success_points for p in points.values())
    goals = {"energy": saved["energy"] is not None and saved["energy"] >= args.goal_energy and within,
             "relief": saved["relief"] is not None and saved["relief"] >= args.goal_relief,
             "cycles": saved["cycles"] is not None and saved["cycles"] >= args.goal_cycles}
    return {"saved": saved, "success_points": points, "success_within_goal": within, "goals_met": goals,
            "all_goals_met": all(goals.values())}


def table(result: dict) -> str:
    def f(x, fmt):
        return "–" if x is None else format(x, fmt)

    lines = ["| policy | paper | strict | cycle time (s) | energy / log (kJ, 95 % CI) | relief arrivals / log | "
             "pressure cycles > 5 MPa / log | peak (MPa) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in result["policies"]:
        ci, e = r["ci95_energy_per_loaded_log_j"], r["energy_per_loaded_log_j"]
        energy = "–" if e is None else f"{e / 1e3:.0f}"
        if e is not None and ci is not None:
            energy += f" ({ci[0] / 1e3:.0f}–{ci[1] / 1e3:.0f})"
        peak = None if r["peak_pressure_max_pa"] is None else r["peak_pressure_max_pa"] / 1e6
        lines.append(f"| `{Path(r['checkpoint']).name}` | {r['success_rate_paper']:.3f} | "
                     f"{r['success_rate_strict']:.3f} | {f(r['mean_time_to_success_s'], '.1f')} | {energy} | "
                     f"{f(r['relief_arrivals_per_loaded_log'], '.1f')} | "
                     f"{f(r['pressure_cycles_per_loaded_log'], '.1f')} | {f(peak, '.1f')} |")
    for c in result["comparisons"]:
        s = c["saved"]
        pct = {k: "–" if v is None else f"{100 * abs(v):.0f} % {'less' if v >= 0 else 'more'}"
               for k, v in s.items()}
        lines.append("")
        lines.append(f"`{Path(c['checkpoint']).name}` against `{Path(result['reference']).name}`, per loaded log: "
                     f"energy {pct['energy']}, relief arrivals {pct['relief']}, pressure cycles {pct['cycles']}; "
                     f"success {c['success_points']['paper']:+.1f} / {c['success_points']['strict']:+.1f} "
                     f"points; goals met: {', '.join(k for k, v in c['goals_met'].items() if v) or 'none'}.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with cli.refusing():
        check_arguments(args)
    machine = load_machine(args.machine)
    rows = []
    for ck in args.checkpoints:
        task = task_config(read_meta(ck), None, machine)
        env = ExudynVecEnv(args.num_envs, make_sim_config("hydraulic"), workers=min(args.workers,
                           args.num_envs), task_config=task, seed=args.seed, spec=machine.spec)
        try:
            env.set_stage(env.cfg.num_stages - 1)
            m = run_episodes(env, load_policy(ck, env), args.episodes).to_dict()
        finally:
            if hasattr(env, "close"):
                env.close()
        rows.append({"checkpoint": str(ck), **summarize(m)})
        print(f"{ck}: paper {m['success_rate_paper']:.3f} strict {m['success_rate_strict']:.3f}", file=sys.stderr)
    result = {"benchmark": "energy_comparison", "fidelity": "exudyn-hydraulic", "episodes": args.episodes,
              "seed": args.seed, "num_envs": args.num_envs, "reference": str(args.checkpoints[0]),
              "goals": {"energy_saved": args.goal_energy, "success_points": args.goal_success_points,
                        "relief_avoided": args.goal_relief, "cycles_avoided": args.goal_cycles},
              "policies": rows,
              "comparisons": [{"checkpoint": r["checkpoint"], **compare_with(rows[0], r, args)} for r in rows[1:]],
              "forwarder": machine.identity(), **provenance("cpu")}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, result)
    atomic_write_text(args.json.with_suffix(".md"), table(result))
    emit_json({k: v for k, v in result.items() if k != "policies"})
    print(f"wrote {args.json} and {args.json.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
