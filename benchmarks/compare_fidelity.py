"""The same policy on every fidelity, on the same seeded episodes.

``python benchmarks/compare_fidelity.py [--fidelities mjwarp mjwarp-hydraulic mjc exudyn-ideal exudyn-hydraulic
exudyn-fmu]
[--episodes N] [--seeds S ...] [--checkpoint CKPT] [--hifi-checkpoint CKPT] [--fmu-map MAP.toml [--fmu PATH]]
[--workers W] [--num-envs N] [--episode-steps T] [--json OUT] [--force]``

Policies: ``--checkpoint`` (default: the shipped low-fi policy ``policies/checkpoints/dart_dr.pt``) runs on every
fidelity; ``--hifi-checkpoint`` (default: ``transfer/checkpoints/hydraulic_dagger.pt`` when it exists) is run too,
as a second policy. The episodes play through :func:`fidelity.episodes.run_episodes`. Metrics per (policy,
fidelity): success (paper/strict, Wilson 95 % CI), mean time to success,
grapple-path deviation from the mujoco-warp run of the same policy (time-aligned RMSE over the first batch),
peak chamber pressures, hydraulic energy per loaded log ("not available" where an FMU function reports no
energy), real-time factor. The ``exudyn-fmu`` row runs ``--fmu-map`` (a machine or single-FMU mapping; ``--fmu``
replaces a single-FMU mapping's FMU; none: the reference circuit FMU), validated before any work. Writes
``--json`` (default ``out/compare_fidelity.json``) and a Markdown table beside it (``compare_fidelity.md``) plus a
success plot (``compare_fidelity.png``); an existing result is kept unless ``--force`` is given. The committed
results under ``benchmarks/results/`` are copies of such outputs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from fidelity.episodes import run_episodes
from fidelity.exudyn.actuation import ActuationConfig, ActuationError, check_actuation
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.lowfi.env import make_env as make_lowfi
from fidelity.machine import add_machine, load_machine, machine_from_args
from fidelity.task import TaskConfig, wilson_interval
from hydraulics.fmu import FmuError
from infra import cli
from infra.files import atomic_output, atomic_write_json, atomic_write_text
from infra.host import provenance
from policies.checkpoint import CheckpointError, check_machine, validate_checkpoint
from policies.evaluate import SHIPPED, load_policy
from transfer.evaluation import path_rmse

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


FIDELITIES = ("mjwarp", "mjwarp-hydraulic", "mjc", "exudyn-ideal", "exudyn-hydraulic", "exudyn-fmu")
#: the mujoco-warp fidelities whose grapple paths the others are compared with (``grapple_path_rmse_m``: mjwarp;
#: ``grapple_path_rmse_like_m``: the one of :data:`LIKE_ACTUATION`)
REFERENCES = ("mjwarp", "mjwarp-hydraulic")
#: fidelity → the mujoco-warp fidelity of like actuation (ideal servos / the hydraulic functions)
LIKE_ACTUATION = {"exudyn-ideal": "mjwarp", "exudyn-hydraulic": "mjwarp-hydraulic", "exudyn-fmu": "mjwarp-hydraulic"}
#: the grapple-path RMSE between like actuation that the default policy should stay under (m)
PATH_RMSE_TARGET_M = 0.3
#: fidelities whose chamber pressures are measured
HYDRAULIC = ("mjwarp-hydraulic", "exudyn-hydraulic", "exudyn-fmu")
HIFI = ROOT / "transfer" / "checkpoints" / "hydraulic_dagger.pt"
METRICS = ("success_rate_paper", "success_rate_strict", "ci95_paper", "ci95_strict", "mean_time_to_success_s",
           "grapple_path_rmse_m", "peak_pressure_pa", "peak_pressure_max_pa", "hydraulic_energy_per_loaded_log_j",
           "real_time_factor", "episodes", "failure_reasons", "solver_failures", "grapple_path_rmse_like_m",
           "like_actuation_reference", "relief_arrivals", "relief_arrivals_per_loaded_log", "pressure_cycles",
           "pressure_cycles_per_loaded_log", "pressure_cycles_per_loaded_log_total")


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/compare_fidelity.py",
                           description="Compare one policy across simulator fidelities on the same episodes.")
    p.add_argument("--fidelities", nargs="+", default=list(FIDELITIES), choices=list(FIDELITIES),
                   help="simulators to run the policies on")
    p.add_argument("--episodes", type=cli.positive_int, default=16, help="episodes per seed and fidelity")
    p.add_argument("--seeds", type=cli.nonnegative_int, nargs="+", default=[0],
                   help="episode seeds (the same on every fidelity)")
    p.add_argument("--checkpoint", type=Path, default=None, help=f"low-fi policy; none: {SHIPPED.relative_to(ROOT)}")
    p.add_argument("--hifi-checkpoint", type=Path, default=None,
                   help=f"second policy, fine-tuned in Exudyn; none: {HIFI.relative_to(ROOT)} when --checkpoint "
                        "is not given either")
    p.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.toml",
                   help="FMU mapping of exudyn-fmu: a machine mapping (the functions it names are FMUs, the others "
                        "on the model) or a single-FMU mapping (all cylinder functions); none: the reference circuit "
                        "FMU")
    p.add_argument("--fmu", type=Path, default=None, help="the FMU of a single-FMU --fmu-map (replaces its path)")
    p.add_argument("--workers", type=cli.nonnegative_int, default=2,
                   help="Exudyn worker processes (0 = in this process)")
    p.add_argument("--num-envs", type=cli.positive_int, default=None, help="worlds per batch; none: min(episodes, 8)")
    p.add_argument("--episode-steps", type=cli.positive_int, default=None,
                   help="control steps per episode; none: the task's")
    p.add_argument("--device", default=None, choices=["cpu", "cuda"],
                   help="mujoco-warp device; none: cuda when present, else cpu")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "compare_fidelity.json",
                   help="result JSON; the .md table and .png plot are written beside it")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json result (and its .md/.png)")
    add_machine(p)
    return p


def make_env(fidelity: str, n: int, seed: int, task, args):
    if fidelity in ("mjwarp", "mjwarp-hydraulic"):
        device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
        actuators = "hydraulic" if fidelity == "mjwarp-hydraulic" else "servo"
        return make_lowfi(n, device=device, task_config=task, seed=seed, actuators=actuators,
                          spec=load_machine(args.machine).spec)
    if fidelity == "mjc":
        return make_lowfi(n, device="cpu", backend="mjc", task_config=task, seed=seed,
                          spec=load_machine(args.machine).spec)

    act = fidelity.split("-", 1)[1]
    return ExudynVecEnv(n, make_sim_config(act, **(fmu_settings(args) if act == "fmu" else {})),
                        workers=min(args.workers, n), task_config=task, seed=seed,
                        spec=load_machine(args.machine).spec)


def fmu_settings(args) -> dict:
    """The FMU fields of the exudyn-fmu row's ActuationConfig (none: the reference circuit FMU)."""
    extra = {"fmu_mapping": str(args.fmu_map)} if args.fmu_map is not None else {}
    if args.fmu is not None:
        extra["fmu_path"] = str(args.fmu)
    return extra


def _merge(ms: list[dict]) -> dict:
    """Pool per-seed metrics (counts added, rates re-derived, maxima taken)."""
    if len(ms) == 1:
        return ms[0]
    n = sum(m["episodes"] for m in ms)
    paper = sum(round(m["success_rate_paper"] * m["episodes"]) for m in ms)
    strict = sum(round(m["success_rate_strict"] * m["episodes"]) for m in ms)
    out = dict(ms[0])
    out.update(episodes=n, success_rate_paper=paper / n, success_rate_strict=strict / n,
               ci95_paper=list(wilson_interval(paper, n)), ci95_strict=list(wilson_interval(strict, n)),
               failure_reasons={k: sum(m["failure_reasons"][k] for m in ms) for k in ms[0]["failure_reasons"]},
               solver_failures=sum(m["solver_failures"] for m in ms), nan_resets=sum(m["nan_resets"] for m in ms),
               wall_time_s=sum(m["wall_time_s"] for m in ms), simulated_s=sum(m["simulated_s"] for m in ms))
    out["real_time_factor"] = out["simulated_s"] / out["wall_time_s"]
    cyc = [m["mean_time_to_success_s"] for m in ms if m["mean_time_to_success_s"] is not None]
    out["mean_time_to_success_s"] = sum(cyc) / len(cyc) if cyc else None
    rm = [m["grapple_path_rmse_m"] for m in ms if m.get("grapple_path_rmse_m") is not None]
    out["grapple_path_rmse_m"] = sum(rm) / len(rm) if rm else None
    like = [m["grapple_path_rmse_like_m"] for m in ms if m.get("grapple_path_rmse_like_m") is not None]
    out["grapple_path_rmse_like_m"] = sum(like) / len(like) if like else None
    if ms[0].get("relief_arrivals") is not None:
        out["relief_arrivals"] = {k: sum(m["relief_arrivals"][k] for m in ms) for k in ms[0]["relief_arrivals"]}
        out["relief_arrivals_per_loaded_log"] = ({k: v / paper for k, v in out["relief_arrivals"].items()} if paper
                                                 else None)
    if ms[0].get("pressure_cycles") is not None:
        out["pressure_cycles"] = {k: sum(m["pressure_cycles"][k] for m in ms) for k in ms[0]["pressure_cycles"]}
        out["pressure_cycles_per_loaded_log"] = ({k: v / paper for k, v in out["pressure_cycles"].items()} if paper
                                                 else None)
        out["pressure_cycles_per_loaded_log_total"] = sum(out["pressure_cycles"].values()) / paper if paper else None
    if ms[0]["peak_pressure_pa"] is not None:
        out["peak_pressure_pa"] = {k: max(m["peak_pressure_pa"][k] for m in ms) for k in ms[0]["peak_pressure_pa"]}
        out["peak_pressure_max_pa"] = max(m["peak_pressure_max_pa"] for m in ms)
    e = [m["hydraulic_energy_j"] for m in ms]
    out["hydraulic_energy_j"] = sum(e) if all(x is not None for x in e) and ms[0]["hydraulic_energy_j"] is not None \
        else None
    out["hydraulic_energy_per_loaded_log_j"] = out["hydraulic_energy_j"] / paper if out["hydraulic_energy_j"] \
        is not None and paper else None
    return out


def policy_checkpoints(args: argparse.Namespace) -> dict[str, Path]:
    """The policies to run: ``lowfi`` (``--checkpoint`` or the shipped one) and ``hifi`` where there is one."""
    policies = {"lowfi": args.checkpoint or SHIPPED}
    hifi = args.hifi_checkpoint or (HIFI if HIFI.exists() and args.checkpoint is None else None)
    if hifi:
        policies["hifi"] = hifi
    return policies


def compare(args: argparse.Namespace) -> dict:
    policies = policy_checkpoints(args)
    kw = {"episode_steps": args.episode_steps} if args.episode_steps else {}
    machine = load_machine(args.machine)
    task = machine.task_config(TaskConfig(stage=1, **kw))
    n = min(args.episodes, args.num_envs or 8)
    results: dict = {}
    for pname, ck in policies.items():
        results[pname] = {"checkpoint": str(ck), "fidelities": {}}
        ref_paths: dict[str, dict[int, object]] = {r: {} for r in REFERENCES}
        order = [r for r in REFERENCES if r in args.fidelities] + [f for f in args.fidelities if f not in REFERENCES]
        for fid in order:
            per_seed = []
            for seed in args.seeds:
                t = time.time()
                env = make_env(fid, n, seed, task, args)
                try:
                    env.set_stage(env.cfg.num_stages - 1)
                    result = run_episodes(env, load_policy(ck, env), args.episodes, traces=True)
                    m, tr = result.to_dict(), result.traces
                finally:
                    if hasattr(env, "close"):
                        env.close()
                if fid in REFERENCES:
                    ref_paths[fid][seed] = tr["p_gb"]
                ref = ref_paths["mjwarp"]
                m["grapple_path_rmse_m"] = path_rmse(tr["p_gb"], ref[seed]) if seed in ref else None
                like = ref_paths[LIKE_ACTUATION[fid]] if fid in LIKE_ACTUATION else {}
                m["like_actuation_reference"] = LIKE_ACTUATION.get(fid)
                m["grapple_path_rmse_like_m"] = path_rmse(tr["p_gb"], like[seed]) if seed in like else None
                m["seed"] = seed
                per_seed.append(m)
                print(f"{pname} {fid} seed {seed}: paper {m['success_rate_paper']:.3f} strict "
                      f"{m['success_rate_strict']:.3f}, {time.time() - t:.0f} s", file=sys.stderr)
            merged = _merge(per_seed)
            merged["per_seed"] = [{k: v for k, v in m.items() if k in ("seed", "success_rate_paper",
                                                                       "success_rate_strict")} for m in per_seed]
            results[pname]["fidelities"][fid] = merged
        results[pname]["like_actuation_path_rmse_m"] = like_actuation_summary(results[pname]["fidelities"])
    return {"episodes_per_seed": args.episodes, "seeds": args.seeds, "episode_steps": task.episode_steps,
            "num_envs": n, "workers": args.workers, "fmu_mapping": None if args.fmu_map is None else str(args.fmu_map),
            "fmu_path": None if args.fmu is None else str(args.fmu), "policies": results,
            **provenance("cpu"), "forwarder": machine.record()}


def like_actuation_summary(fidelities: dict) -> dict:
    """Per Exudyn fidelity that ran with its like-actuation reference: the reference, the grapple-path RMSE (m, mean
    over seeds) and whether it is under :data:`PATH_RMSE_TARGET_M`."""
    out = {}
    for fid, m in fidelities.items():
        rmse = m.get("grapple_path_rmse_like_m")
        if rmse is not None:
            out[fid] = {"reference": m["like_actuation_reference"], "path_rmse_m": rmse,
                        "target_m": PATH_RMSE_TARGET_M, "pass": rmse < PATH_RMSE_TARGET_M}
    return out


def _relief_cell(m: dict) -> str:
    """Relief arrivals per loaded log, all functions together, then the two other functions with the most and the
    grapple's ("–" where not counted or no log was loaded). A clamping grapple reaches relief once per grasp by
    design (the servo layer holds its valve open at the closed end), so its arrivals are shown apart."""
    per_log = m.get("relief_arrivals_per_loaded_log")
    if per_log is None:
        return "–"
    top = sorted(((v, k) for k, v in per_log.items() if k != "grapple" and v > 0), reverse=True)[:2]
    parts = [f"{k} {v:.1f}" for v, k in top] + [f"grapple {per_log.get('grapple', 0.0):.1f}"]
    return f"{sum(per_log.values()):.1f} ({', '.join(parts)})"


def _energy_cell(fidelity: str, m: dict) -> str:
    """Energy per loaded log (kJ): "not available" on an Exudyn hydraulic row without energy (an FMU function that
    reports none), "–" where it does not apply (MuJoCo, ideal servos, no loaded log)."""
    e = m["hydraulic_energy_per_loaded_log_j"]
    if e is not None:
        return f"{e / 1e3:.1f}"
    hydraulic = fidelity in HYDRAULIC
    return "not available" if hydraulic and m.get("hydraulic_energy_j") is None else "–"


def _like_cell(m: dict) -> str:
    """Path RMSE against the like-actuation reference, with the reference's name ("–" where there is none)."""
    rmse = m.get("grapple_path_rmse_like_m")
    return "–" if rmse is None else f"{rmse:.3f} ({m['like_actuation_reference']})"


def markdown(res: dict) -> str:
    lines = ["| policy | fidelity | success paper (95 % CI) | success strict | time to success (s) "
             "| path RMSE vs mjwarp (m) | path RMSE vs like actuation (m) | peak pressure (MPa) | energy / log (kJ) "
             "| relief arrivals / log | real-time factor |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda v, s="{:.2f}": "–" if v is None else s.format(v)  # noqa: E731
    for pname, p in res["policies"].items():
        for fid, m in p["fidelities"].items():
            lines.append(f"| {pname} | {fid} | {m['success_rate_paper']:.2f} ({m['ci95_paper'][0]:.2f}–"
                         f"{m['ci95_paper'][1]:.2f}) | {m['success_rate_strict']:.2f} | "
                         f"{f(m['mean_time_to_success_s'])} | "
                         f"{f(m['grapple_path_rmse_m'], '{:.3f}')} | "
                         f"{_like_cell(m)} | "
                         f"{f(m['peak_pressure_max_pa'] and m['peak_pressure_max_pa'] / 1e6, '{:.1f}')} | "
                         f"{_energy_cell(fid, m)} | {_relief_cell(m)} | "
                         f"{f(m['real_time_factor'], '{:.1f}')} |")
    return "\n".join(lines) + "\n"


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(1, len(res["policies"]))
    for i, (pname, p) in enumerate(res["policies"].items()):
        fids = list(p["fidelities"])
        vals = [p["fidelities"][f]["success_rate_paper"] for f in fids]
        lo = [v - p["fidelities"][f]["ci95_paper"][0] for v, f in zip(vals, fids)]
        hi = [p["fidelities"][f]["ci95_paper"][1] - v for v, f in zip(vals, fids)]
        ax.bar([x + i * width for x in range(len(fids))], vals, width, yerr=[lo, hi], label=pname, capsize=3)
        ax.set_xticks([x + 0.4 - width / 2 for x in range(len(fids))], fids)
    ax.set_ylabel("success (paper), 95 % CI")
    ax.set_ylim(0, 1.05)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100, format="png")
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    with cli.refusing():
        for flag, values in (("--fidelities", args.fidelities), ("--seeds", args.seeds)):
            if len(set(values)) != len(values):
                raise cli.CliError(f"{flag} repeats a value: {' '.join(map(str, values))}")
        if any(r in args.fidelities for r in REFERENCES):
            cli.refuse_missing_cuda(args.device or "cpu")
        cli.refuse_existing_output(args.json, "--json", args.force)
    if args.fmu is not None and args.fmu_map is None:
        cli.fail("pass both --fmu and --fmu-map (--fmu replaces the FMU of a single-FMU mapping), or --fmu-map alone")
    if (args.fmu is not None or args.fmu_map is not None) and "exudyn-fmu" not in args.fidelities:
        cli.fail("--fmu/--fmu-map are for the exudyn-fmu fidelity, which --fidelities leaves out")
    if args.fmu_map is not None:
        for flag, path in (("--fmu-map", args.fmu_map), ("--fmu", args.fmu)):
            if path is not None and not path.is_file():
                cli.fail(f"{flag} {path} does not exist")
        try:  # the mapping parses and every FMU validates (units included), before any work
            check_actuation(ActuationConfig(backend="fmu", **fmu_settings(args)))
        except (FmuError, ActuationError, OSError) as exc:
            cli.fail(f"FMU/mapping problem: {exc}")
    machine = machine_from_args(args)
    try:
        for ck in policy_checkpoints(args).values():
            validate_checkpoint(ck)
            check_machine(ck, machine.identity())
    except CheckpointError as exc:
        hint = "" if args.checkpoint else " (no shipped low-fidelity policy yet; pass --checkpoint)"
        cli.fail(f"{exc}{hint}")
    res = compare(args)
    md = markdown(res)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(args.json.with_suffix(".png")) as tmp:
        plot(res, tmp)
    atomic_write_text(args.json.with_suffix(".md"), md)
    atomic_write_json(args.json, res)  # last: its presence marks a finished result
    print(md)
    return res


if __name__ == "__main__":
    cli.run_main(main)
