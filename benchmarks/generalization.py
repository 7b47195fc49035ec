"""Generalization table (paper §6): a policy on unseen log radii, elevated ground, rough terrain and inclination.

``python benchmarks/generalization.py --checkpoint PATH --device cuda --episodes 1024`` evaluates the policy (default:
the shipped one) on each scenario with ``policies.evaluate`` and writes ``--json`` (default
``out/generalization_<tag>.json``) plus a Markdown table with the paper's numbers beside ours (``--tag dr`` for the
domain-randomized policy).
"""

from __future__ import annotations

from pathlib import Path

from infra import cli
from infra.files import atomic_write_json, atomic_write_text
from infra.host import provenance
from policies import evaluate as ev
from policies.checkpoint import CheckpointError

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)

# The paper's best agent (shared/reference/forwarder-spec-facts.md); None where the paper gives no number.
SCENARIOS: list[tuple[str, list[str], float | None]] = [
    ("nominal", [], 0.94),
    ("log radius -50 %", ["--log-radius-scale", "0.5"], 0.18),
    ("log radius -25 %", ["--log-radius-scale", "0.75"], 0.30),
    ("log radius -10 %", ["--log-radius-scale", "0.9"], 0.80),
    ("log radius +10 %", ["--log-radius-scale", "1.1"], 0.94),
    ("log radius +25 %", ["--log-radius-scale", "1.25"], 0.78),
    ("log radius +50 %", ["--log-radius-scale", "1.5"], 0.51),
    *[(f"ground +{h:.1f} m (paper ≈ −13 % per 0.2 m)", ["--ground-height", f"{h:.1f}"], max(0.0, 0.94 - 0.13 * k))
      for k, h in enumerate((0.2, 0.4, 0.6, 0.8, 1.0), start=1)],
    ("rough terrain (cubes ≤ 0.3 m)", ["--terrain-roughness", "0.3"], 0.76),
    ("incline 5°", ["--incline-deg", "5"], None),
    ("incline 10°", ["--incline-deg", "10"], None),
    # not in the paper: slow, flow-limited actuators (set-point speed share; the hydraulic model's typical gap)
    ("slow actuators 70 %", ["--actuator-rate-scale", "0.7"], None),
    ("slow actuators 50 %", ["--actuator-rate-scale", "0.5"], None),
    ("slow actuators 50 % + 0.15 s lag", ["--actuator-rate-scale", "0.5", "--actuator-lag-s", "0.15"], None),
]


SCENARIO_NAMES = tuple(name for name, _, _ in SCENARIOS)


def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python benchmarks/generalization.py", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=ev.SHIPPED, help="policy to evaluate")
    p.add_argument("--episodes", type=cli.positive_int, default=1024, help="episodes per scenario")
    p.add_argument("--seed", type=cli.nonnegative_int, default=2024, help="episode seed (the same for every scenario)")
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"], help="mujoco-warp device")
    p.add_argument("--only", nargs="*", default=None, help="scenario names to run; none: all")
    p.add_argument("--tag", default="paper_policy", help="name of the result (file name and table)")
    p.add_argument("--json", type=Path, default=None, help="result file; none: out/generalization_<tag>.json")
    args = p.parse_args(argv)
    out = args.json or ROOT / "out" / f"generalization_{args.tag}.json"
    with cli.refusing(CheckpointError):
        unknown = [name for name in args.only or () if name not in SCENARIO_NAMES]
        if unknown:
            raise cli.CliError(f"--only: unknown scenario {unknown[0]!r} (known: "
                               f"{', '.join(repr(n) for n in SCENARIO_NAMES)})")
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_file(out, "--json")
        ev.validate_checkpoint(args.checkpoint)
    rows = []
    for name, flags, paper in SCENARIOS:
        if args.only and name not in args.only:
            continue
        eargs = ev.build_parser().parse_args(flags)
        r = ev.evaluate(args.checkpoint, args.episodes, args.seed, args.device, eargs, progress=False)
        rows.append({"scenario": name, "flags": flags, "paper_success": paper,
                     "success_rate_paper": r["success_rate_paper"], "success_rate_strict": r["success_rate_strict"],
                     "ci95_paper": r["ci95_paper"], "episodes": r["episodes"]})
        print(f"{name:32s} ours {r['success_rate_paper']:.3f} (strict {r['success_rate_strict']:.3f})  paper {paper}")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, {"benchmark": "generalization", "checkpoint": str(args.checkpoint),
                            **provenance(args.device), "rows": rows})
    lines = ["| scenario | paper | ours (paper criterion, 95 % CI) | ours (strict) |", "|---|---:|---:|---:|"]
    for r in rows:
        paper = "—" if r["paper_success"] is None else f"{r['paper_success']:.2f}"
        lo, hi = r["ci95_paper"]
        lines.append(f"| {r['scenario']} | {paper} | {r['success_rate_paper']:.3f} ({lo:.2f}–{hi:.2f}) | "
                     f"{r['success_rate_strict']:.3f} |")
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    cli.run_main(main)
