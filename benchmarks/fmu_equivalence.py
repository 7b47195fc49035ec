"""The FMU back-end against the model hydraulic back-end of the Exudyn crane, on the same seeded oracle episodes.

``python benchmarks/fmu_equivalence.py [--episodes 64] [--workers 2] [--seed 0] [--episode-steps T]
[--fmu-map MAP.toml] [--json out/fmu_equivalence.json] [--force]``

Both back-ends (``ActuationConfig(backend="hydraulic")`` and ``backend="fmu"``: without ``--fmu-map`` the reference
circuit FMU with the forwarder's six functions on one pump; with it, the mapping's FMU functions beside the model
ones on the shared pump, e.g. ``hydraulics/fmus/reference_machine.toml``: the reference cylinder FMU on the four
cylinders, validated before any work) play the scripted oracle (:class:`fidelity.oracle.Oracle`) on
:class:`fidelity.exudyn.env.ExudynVecEnv` with the same seed, so episode i starts from the same state on both;
their batches alternate (one batch model, the same batch FMU) so a change of the machine's load hits both.
Reported per back-end: success (paper and strict criteria, Wilson 95 % interval), hydraulic energy per loaded log
(pump energy of every coupling step summed over the episodes, divided by the loaded logs), wall time of the episode
loop; and between them: whether each success rate lies in the other's interval, the relative energy difference,
per episode the RMS of (p_fmu − p_model) over the RMS of p_model for all twelve chambers at every control period
(max and mean over the episodes), the largest joint-coordinate difference, and the wall-time ratio FMU / model.

Writes ``--json`` and a Markdown table beside it (``.md``), atomically; an existing result is refused before any
work unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fidelity.exudyn.actuation import ActuationConfig, ActuationError, check_actuation
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.oracle import Oracle
from fidelity.task import TaskConfig, wilson_interval
from hydraulics._core.binding import LIBRARY as CORE_LIBRARY
from hydraulics.fmu import FmuError
from hydraulics.fmus.build import circuit_guid, guid
from infra import cli
from infra.files import atomic_write_json, atomic_write_text
from infra.host import provenance

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("hydraulic", "fmu")


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/fmu_equivalence.py",
                           description="FMU back-end vs model hydraulic back-end on the same seeded Exudyn oracle "
                                       "episodes.")
    p.add_argument("--episodes", type=cli.positive_int, default=64, help="episodes per back-end")
    p.add_argument("--workers", type=cli.nonnegative_int, default=2,
                   help="Exudyn worker processes per back-end (one world each)")
    p.add_argument("--seed", type=cli.nonnegative_int, default=0, help="episode seed (the same for both back-ends)")
    p.add_argument("--episode-steps", type=cli.positive_int, default=None,
                   help="control periods per episode (at least 2); none: the task's")
    p.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.toml",
                   help="FMU mapping of the fmu back-end (machine or single-FMU); none: the reference circuit FMU")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "fmu_equivalence.json",
                   help="result JSON; the .md table is written beside it")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json result (and its .md)")
    return p


class _Run:
    """One back-end's env, oracle and per-episode records."""

    def __init__(self, backend: str, num_envs: int, workers: int, seed: int, task: TaskConfig,
                 fmu_mapping: Path | None = None) -> None:
        self.backend = backend
        extra = {"fmu_mapping": str(fmu_mapping)} if backend == "fmu" and fmu_mapping is not None else {}
        self.env = ExudynVecEnv(num_envs, make_sim_config(backend, **extra), workers=workers, task_config=task,
                                seed=seed)
        self.oracle = Oracle(num_envs, self.env.device, self.env.spec, self.env.cfg.control_dt_s)
        self.wall_s = 0.0
        self.paper: list[bool] = []
        self.strict: list[bool] = []
        self.energy_j: list[float] | None = [] if self.env.sim.energy_available else None  # None: not available
        self.pressures: list[np.ndarray] = []  # per episode (T - 1, 2, 6) Pa
        self.qpos: list[np.ndarray] = []  # per episode (T - 1, nq)
        self.solver_failures = 0

    def batch(self, take: int) -> None:
        """Play one batch of episodes (every world one episode) and keep the first ``take`` worlds' records."""
        env, n = self.env, self.env.num_envs
        T = env.max_episode_length
        press, qpos = np.zeros((T - 1, n, 2, 6)), np.zeros((T - 1, n, env.sim.mj_model.nq))
        energy = np.zeros(n)
        t0 = time.perf_counter()
        env.reset()
        self.oracle.reset(torch.ones(n, dtype=torch.bool))
        for k in range(T):
            _, _, _, extras = env.step(self.oracle.act(env.sim.state()))
            self.solver_failures += len(extras["solver_failures"])
            if self.energy_j is not None:
                energy += env.sim.energy()
            if k < T - 1:  # the last step's state is the next episode's reset state
                press[k] = env.sim.pressures()
                qpos[k] = env.sim.qpos().numpy()
        self.wall_s += time.perf_counter() - t0
        out = env.last_outcome
        self.paper += out["success_paper"][:take].tolist()
        self.strict += out["success_strict"][:take].tolist()
        if self.energy_j is not None:
            self.energy_j += energy[:take].tolist()
        self.pressures += [press[:, i].copy() for i in range(take)]
        self.qpos += [qpos[:, i].copy() for i in range(take)]

    def metrics(self, task: TaskConfig) -> dict:
        n = len(self.paper)
        paper, strict = sum(self.paper), sum(self.strict)
        energy = None if self.energy_j is None else float(sum(self.energy_j))
        return {"backend": self.backend, "episodes": n, "success_rate_paper": paper / n,
                "ci95_paper": list(wilson_interval(paper, n)), "success_rate_strict": strict / n,
                "ci95_strict": list(wilson_interval(strict, n)), "hydraulic_energy_j": energy,
                "loaded_logs": paper,
                "hydraulic_energy_per_loaded_log_j": energy / paper if energy is not None and paper else None,
                "peak_chamber_pressure_pa": float(max(p.max() for p in self.pressures)),
                "solver_failures": self.solver_failures, "wall_time_s": self.wall_s,
                "real_time_factor": n * task.episode_steps * task.control_dt_s / self.wall_s}

    def close(self) -> None:
        self.env.close()


def _inside(rate: float, ci: list[float]) -> bool:
    return ci[0] <= rate <= ci[1]


def compare(args: argparse.Namespace) -> dict:
    task = TaskConfig() if args.episode_steps is None else TaskConfig(episode_steps=args.episode_steps)
    num_envs = min(args.episodes, max(1, args.workers))
    load_before = os.getloadavg()
    runs = {b: _Run(b, num_envs, args.workers, args.seed, task, args.fmu_map) for b in BACKENDS}
    try:
        done = 0
        while done < args.episodes:
            take = min(num_envs, args.episodes - done)
            for b in BACKENDS:  # the same batch on both back-ends, one after the other
                runs[b].batch(take)
            done += take
            model, fmu = runs["hydraulic"], runs["fmu"]
            print(f"{done}/{args.episodes} episodes: paper model {sum(model.paper)}, fmu {sum(fmu.paper)}; wall "
                  f"{model.wall_s:.0f} s model, {fmu.wall_s:.0f} s fmu", file=sys.stderr)
        m = {b: r.metrics(task) for b, r in runs.items()}
        model, fmu = runs["hydraulic"], runs["fmu"]
        rel_rms, dq = [], []
        for pm, pf, qm, qf in zip(model.pressures, fmu.pressures, model.qpos, fmu.qpos):
            rel_rms.append(float(np.sqrt(np.mean((pf - pm) ** 2)) / np.sqrt(np.mean(pm ** 2))))
            dq.append(float(np.abs(qf - qm).max()))
    finally:
        for r in runs.values():
            r.close()
    mm, mf = m["hydraulic"], m["fmu"]
    em, ef = mm["hydraulic_energy_per_loaded_log_j"], mf["hydraulic_energy_per_loaded_log_j"]
    comparison = {
        "success_paper_each_within_others_ci95": _inside(mm["success_rate_paper"], mf["ci95_paper"])
        and _inside(mf["success_rate_paper"], mm["ci95_paper"]),
        "success_strict_each_within_others_ci95": _inside(mm["success_rate_strict"], mf["ci95_strict"])
        and _inside(mf["success_rate_strict"], mm["ci95_strict"]),
        "same_outcome_episodes": sum(a == b for a, b in zip(model.paper, fmu.paper)),
        "energy_per_loaded_log_rel_diff": (ef - em) / em if em and ef is not None else None,
        "pressure_rel_rms_max": max(rel_rms), "pressure_rel_rms_mean": float(np.mean(rel_rms)),
        "joint_coordinate_max_abs_diff": max(dq),
        "wall_time_ratio_fmu_to_model": mf["wall_time_s"] / mm["wall_time_s"],
    }
    return {"episodes": args.episodes, "seed": args.seed, "workers": args.workers, "num_envs": num_envs,
            "episode_steps": task.episode_steps, "control_dt_s": task.control_dt_s, "backends": m,
            "comparison": comparison, "per_episode_pressure_rel_rms": rel_rms,
            "load_average_before": list(load_before), "load_average_after": list(os.getloadavg()),
            "command": "python benchmarks/fmu_equivalence.py " + " ".join(sys.argv[1:]),
            "fmu_mapping": None if args.fmu_map is None else str(args.fmu_map),
            "hydraulic_core_source_hash": CORE_LIBRARY.source_hash(None),
            "circuit_fmu_guid": circuit_guid(2) if args.fmu_map is None else None,
            "cylinder_fmu_guid": guid(2) if args.fmu_map is not None else None, **provenance("cpu")}


def markdown(res: dict) -> str:
    m, c = res["backends"], res["comparison"]
    f = lambda v, s: "–" if v is None else s.format(v)  # noqa: E731
    fmu = "the reference circuit FMU" if res.get("fmu_mapping") is None else f"`{res['fmu_mapping']}`"
    lines = [f"Same {res['episodes']} seeded Exudyn oracle episodes (seed {res['seed']}, {res['workers']} workers), "
             f"model hydraulics vs {fmu}, machine: {res['machine']['cpu']} ({res['machine']['cpu_cores']} cores).",
             "",
             "| back-end | success paper (95 % CI) | success strict (95 % CI) | energy / loaded log (kJ) | "
             "peak pressure (MPa) | wall time (s) | real-time factor |", "|---|---|---|---|---|---|---|"]
    for b in BACKENDS:
        x = m[b]
        e = x["hydraulic_energy_per_loaded_log_j"]
        lines.append(f"| {b} | {x['success_rate_paper']:.3f} ({x['ci95_paper'][0]:.3f}–{x['ci95_paper'][1]:.3f}) | "
                     f"{x['success_rate_strict']:.3f} ({x['ci95_strict'][0]:.3f}–{x['ci95_strict'][1]:.3f}) | "
                     f"{'not available' if x['hydraulic_energy_j'] is None else f(e and e / 1e3, '{:.2f}')} | "
                     f"{x['peak_chamber_pressure_pa'] / 1e6:.1f} | {x['wall_time_s']:.1f} | "
                     f"{x['real_time_factor']:.1f} |")
    lines += ["", "| comparison | value |", "|---|---|",
              f"| success (paper) each within the other's 95 % CI | {c['success_paper_each_within_others_ci95']} |",
              f"| success (strict) each within the other's 95 % CI | {c['success_strict_each_within_others_ci95']} |",
              f"| episodes with the same outcome | {c['same_outcome_episodes']} / {res['episodes']} |",
              f"| energy per loaded log, (FMU − model) / model | "
              f"{f(c['energy_per_loaded_log_rel_diff'], '{:.2e}')} |",
              f"| pressure RMS difference / RMS pressure, max over episodes | {c['pressure_rel_rms_max']:.2e} |",
              f"| pressure RMS difference / RMS pressure, mean over episodes | {c['pressure_rel_rms_mean']:.2e} |",
              f"| largest joint-coordinate difference (rad or m) | {c['joint_coordinate_max_abs_diff']:.2e} |",
              f"| wall time FMU / model | {c['wall_time_ratio_fmu_to_model']:.2f} |"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    md_path = args.json.with_suffix(".md")
    with cli.refusing():
        if args.episode_steps is not None and args.episode_steps <= 1:
            raise cli.CliError(f"--episode-steps must be at least 2, got {args.episode_steps}")
        for p in (args.json, md_path):
            cli.refuse_existing_output(p, "--json", args.force)
        if args.fmu_map is not None and not args.fmu_map.is_file():
            raise cli.CliError(f"--fmu-map {args.fmu_map} does not exist")
    if args.fmu_map is not None:
        try:  # the mapping parses and every FMU validates, before any work
            check_actuation(ActuationConfig(backend="fmu", fmu_mapping=str(args.fmu_map)))
        except (FmuError, ActuationError) as exc:
            cli.fail(f"FMU/mapping problem: {exc}")
    res = compare(args)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(res)
    atomic_write_text(md_path, text)
    atomic_write_json(args.json, res)  # last: its presence marks a finished result
    print(text)
    return res


if __name__ == "__main__":
    cli.run_main(main)
