"""The log-loading task on the high-fidelity Exudyn forwarder: vector env (rsl-rl-lib 5.x ``VecEnv``), single env,
replay writer and the oracle CLI.

* :class:`ExudynVecEnv` is :class:`fidelity.env.LogLoadingEnv` (same action mapping, observation, reward,
  success, extras and auto-reset code) over :class:`fidelity.exudyn.sim.ExudynVecSim`, whose worlds run in worker
  processes. A world whose solver fails ends its episode (counted in ``extras["log"]["/nan_resets"]``, the reason
  in ``extras["solver_failures"]`` and :attr:`ExudynVecEnv.failure_log`, one stderr line while
  :attr:`ExudynVecEnv.print_failures`) and is rebuilt; the env keeps running.
* :class:`ExudynEnv` is one world in this process with ``reset(seed)`` / ``step(action)``.
* :class:`ReplayWriter` stores per-step qpos in the MuJoCo model's layout (9 crane joints + log pos/quat) to an
  ``.npz`` (key ``qpos``, plus ``dt``) that ``python -m fidelity.lowfi.render --qpos FILE`` renders with the same
  geometry.

Oracle CLI::

    python -m fidelity.exudyn --oracle --episodes 50 --actuators hydraulic --workers 2 \
        --json benchmarks/results/exudyn_oracle.json [--replay episode.npz]
    python -m fidelity.exudyn --oracle --actuators fmu --fmu-map MAP.toml --episodes 16   # your FMUs (docs/fmu.md)

The result has success (both criteria, Wilson 95 % intervals), the outcomes (``failure_reasons`` over
:data:`fidelity.episodes.OUTCOMES`, ``solver_failure`` included), solver failures with their messages, peak chamber
pressure and the hydraulic energy per loaded log (None — printed "not available" — where an FMU function reports no
energy), all of the scored episodes (:mod:`fidelity.episodes`: one per world and batch, ending at its first timeout
or solver failure; what a reset world plays after that is not scored). stdout gets a short summary
(:func:`oracle_summary`); the full result JSON goes to ``--json`` (and to stdout with ``--print-json``).

The two success criteria are different sets of episodes, so either rate can be the higher one: *paper* (Kurinov
et al.) is the log's centre within 0.82 m of the target at the end of the episode; *strict* is the log released
(jaws open), at rest and inside the bunk — a log lying in the bunk away from the target point passes strict and
fails paper, one held in the grapple over the target passes paper and fails strict.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fidelity.env import LogLoadingEnv
from fidelity.episodes import run_episodes, solver_failure_line
from fidelity.exudyn.actuation import ActuationConfig, ActuationError, check_actuation
from fidelity.exudyn.model import EXUDYN_STEP_S, ContactConfig, ExudynModelConfig
from fidelity.exudyn.sim import ExudynSimConfig, ExudynVecSim
from fidelity.machine import Machine, add_machine, load_machine, machine_from_args
from fidelity.oracle import Oracle, OracleActor
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import TaskConfig
from hydraulics.fmu import FmuError
from infra import cli
from infra.files import atomic_output
from infra.host import emit_json, provenance


def make_sim_config(actuators: str = "hydraulic", contact: bool = True, step_s: float = EXUDYN_STEP_S,
                    **actuation) -> ExudynSimConfig:
    """Convenience: an :class:`ExudynSimConfig` for a back-end name (``ideal``/``hydraulic``/``fmu``)."""
    return ExudynSimConfig(model=ExudynModelConfig(step_s=step_s, contact=ContactConfig(enabled=contact)),
                           actuation=ActuationConfig(backend=actuators, coupling_step_s=step_s, **actuation))


class ExudynVecEnv(LogLoadingEnv):
    """rsl-rl VecEnv of the log-loading task on N Exudyn worlds (``workers`` processes; 0 = in this process).
    :attr:`print_failures` (default True): print one stderr line per solver failure (an evaluator that scores
    episodes turns it off and prints those of its scored episodes, :class:`fidelity.episodes.EpisodeScorer`)."""

    def __init__(self, num_envs: int, sim_config: ExudynSimConfig | None = None, workers: int = 0,
                 task_config: TaskConfig = TaskConfig(), seed: int = 0, spec: ForwarderSpec = DEFAULT_SPEC) -> None:
        sim_config = sim_config or make_sim_config()
        self.failure_log: list[tuple[int, str]] = []
        self.print_failures = True
        sim = ExudynVecSim(num_envs, spec, sim_config, workers=workers, control_dt_s=task_config.control_dt_s)
        super().__init__(sim, task_config, seed=seed, spec=spec)

    def _step(self, actions: torch.Tensor):
        n_before = len(self.sim.failure_log)
        obs, reward, done, extras = super()._step(actions)
        new = self.sim.failure_log[n_before:]
        if new:
            self.failure_log += new
            if self.print_failures:
                for i, reason in new:
                    print(solver_failure_line(i, reason), file=sys.stderr)
        extras["solver_failures"] = new
        return obs, reward, done, extras

    def close(self) -> None:
        self.sim.close()


class ExudynEnv:
    """One Exudyn world with ``reset(seed)`` / ``step(action)``; observation (53,), action (6,) in [−1, 1]."""

    def __init__(self, sim_config: ExudynSimConfig | None = None, task_config: TaskConfig = TaskConfig(),
                 spec: ForwarderSpec = DEFAULT_SPEC) -> None:
        self.vec = ExudynVecEnv(1, sim_config, workers=0, task_config=task_config, spec=spec)

    @property
    def sim(self) -> ExudynVecSim:
        return self.vec.sim

    def reset(self, seed: int | None = None) -> np.ndarray:
        return self.vec.reset(seed)["policy"][0].numpy()

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        a = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(1, -1))
        obs, rew, done, extras = self.vec.step(a)
        return obs["policy"][0].numpy(), float(rew[0]), bool(done[0]), extras

    def close(self) -> None:
        self.vec.close()


class ReplayWriter:
    """Collects per-step qpos (MuJoCo layout) of one world and saves them as ``.npz`` (``qpos``, ``dt``)."""

    def __init__(self, sim: ExudynVecSim, world: int = 0) -> None:
        self.sim, self.world = sim, world
        self.frames: list[np.ndarray] = []

    def record(self) -> None:
        self.frames.append(self.sim.qpos()[self.world].numpy().copy())

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, qpos=np.stack(self.frames), dt=self.sim.control_dt_s)
        return path


def run_oracle(episodes: int, actuators: str = "hydraulic", workers: int = 2, seed: int = 0,
               num_envs: int | None = None, replay: Path | None = None, episode_steps: int | None = None,
               progress: bool = True, memoryless: bool = False, fmu_mapping: str | None = None,
               machine: Machine | None = None) -> dict:
    """Run the scripted oracle (:class:`fidelity.oracle.Oracle`; ``memoryless``: its state-only mode, the
    imitation expert) on the Exudyn env through :func:`fidelity.episodes.run_episodes`; return the settings and the
    result schema (:meth:`fidelity.episodes.EpisodeResult.to_dict`: success statistics, outcomes over
    :data:`fidelity.episodes.OUTCOMES`, solver failures with their messages, peak chamber pressure, the energy per
    loaded log, all of the scored episodes). ``replay``: write world 0's first episode there (:class:`ReplayWriter`).
    ``fmu_mapping``: a machine or single-FMU mapping for ``actuators="fmu"`` (docs/fmu.md). ``machine``: the crane,
    bunk and log start region (default: the shipped paper forwarder)."""
    machine = machine or load_machine()
    task = machine.task_config(TaskConfig() if episode_steps is None else TaskConfig(episode_steps=episode_steps))
    num_envs = min(episodes, num_envs or max(1, workers))
    extra = {"fmu_mapping": str(fmu_mapping)} if fmu_mapping else {}
    env = ExudynVecEnv(num_envs, make_sim_config(actuators, **extra), workers=workers, task_config=task,
                       seed=seed, spec=machine.spec)
    oracle = Oracle(num_envs, env.device, env.spec, env.cfg.control_dt_s, memoryless=memoryless)
    energy_on = env.sim.energy_available and actuators != "ideal"
    t0 = time.time()

    def report(score) -> None:
        n_paper, n_total = score.paper, score.episodes
        per_log = ("not available" if not energy_on else
                   f"{score.energy_j / n_paper / 1e3:.1f} kJ" if n_paper else "–")
        print(f"exudyn oracle ({actuators}): {n_total}/{episodes}, strict {score.strict / n_total:.3f}, "
              f"paper {n_paper / n_total:.3f}, energy per loaded log {per_log}, {time.time() - t0:.0f} s",
              file=sys.stderr)

    try:
        result = run_episodes(env, OracleActor(oracle, env), episodes, hydraulic=actuators != "ideal",
                              traces=replay is not None, progress=report if progress else None)
        if replay is not None:
            writer = ReplayWriter(env.sim)
            writer.frames = list(result.traces["qpos"])
            writer.save(replay)
    finally:
        env.close()
    return {
        "seed": seed, "actuators": actuators, "fmu_mapping": str(fmu_mapping) if fmu_mapping else None,
        "memoryless": memoryless, "workers": workers, "num_envs": num_envs, **result.to_dict(),
        **provenance("cpu"), "forwarder": machine.record(),
    }


def oracle_summary(result: dict) -> str:
    """Three lines for the terminal: both success rates with their 95 % intervals and what each criterion means,
    the failure reasons, solver failures, peak pressure, energy per loaded log and speed."""
    def rate(name: str) -> str:
        lo, hi = result[f"ci95_{name}"]
        return f"{name} {result[f'success_rate_{name}']:.3f} (95 % CI {lo:.2f}–{hi:.2f})"

    failures = ", ".join(f"{k} {v}" for k, v in result["failure_reasons"].items() if v and k != "success") or "none"
    energy = result["hydraulic_energy_per_loaded_log_j"]
    pressure = result["peak_pressure_max_pa"]
    return "\n".join([
        f"exudyn oracle, {result['actuators']} actuators, {result['episodes']} episodes: {rate('paper')}, "
        f"{rate('strict')}",
        "  paper: log centre within 0.82 m of the target at the end; strict: released, at rest, inside the bunk "
        "(different sets of episodes, so strict can exceed paper)",
        f"  failures: {failures}; solver failures {result['solver_failures']}"
        + (f"; peak chamber pressure {pressure / 1e6:.1f} MPa" if pressure is not None else "")
        + (f"; energy per loaded log {energy / 1e3:.1f} kJ" if energy is not None else "")
        + f"; {result['real_time_factor']:.1f}× real time ({result['wall_time_s']:.0f} s)"])


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python -m fidelity.exudyn",
                                description="Exudyn forwarder: run the scripted oracle and report success.")
    parser.add_argument("--oracle", action="store_true", help="run the scripted IK oracle (the only mode)")
    parser.add_argument("--episodes", type=cli.positive_int, default=50, help="oracle episodes")
    parser.add_argument("--actuators", default="hydraulic", choices=["ideal", "hydraulic", "fmu"],
                        help="ideal: joints follow the commands; hydraulic: the model valves, cylinders, motors and "
                             "pump; fmu: FMUs (--fmu-map)")
    parser.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.toml",
                        help="FMU mapping: a machine mapping ([functions.<name>]: those functions are FMUs, the "
                             "others on the model) or a single-FMU mapping (all cylinder functions); implies "
                             "--actuators fmu; none: the reference circuit FMU (docs/fmu.md)")
    parser.add_argument("--workers", type=cli.nonnegative_int, default=2,
                        help="worker processes (one Exudyn system each; 0 = in this process)")
    parser.add_argument("--num-envs", type=cli.positive_int, default=None, help="worlds (default: = workers)")
    parser.add_argument("--seed", type=cli.nonnegative_int, default=0, help="episode seed")
    parser.add_argument("--episode-steps", type=cli.positive_int, default=None,
                        help="override TaskConfig.episode_steps")
    parser.add_argument("--json", type=Path, default=None, help="write the full result JSON here")
    parser.add_argument("--print-json", action="store_true",
                        help="print the full result JSON on stdout instead of the summary")
    parser.add_argument("--replay", type=Path, default=None, help="write the first episode's qpos .npz here")
    parser.add_argument("--memoryless", action="store_true", help="the oracle's state-only mode (imitation expert)")
    add_machine(parser)
    cli.add_verbose(parser)
    args = parser.parse_args(argv)
    machine = machine_from_args(args)
    with cli.refusing(FmuError, ActuationError):  # before any Exudyn world is built
        if not args.oracle:
            raise cli.CliError("nothing to do: pass --oracle")
        for flag, path in (("--json", args.json), ("--replay", args.replay)):
            if path is not None:
                cli.refuse_unwritable_file(path, flag)
        if args.fmu_map is None and args.actuators == "fmu" and machine.fmu_mapping is not None:
            args.fmu_map = machine.fmu_mapping  # the machine file's FMU mapping
        if args.fmu_map is not None:
            if args.actuators == "hydraulic":  # the default: --fmu-map implies fmu
                args.actuators = "fmu"
            if args.actuators != "fmu":
                raise cli.CliError(f"--fmu-map needs --actuators fmu, got --actuators {args.actuators}")
            check_actuation(ActuationConfig(backend="fmu", fmu_mapping=str(args.fmu_map)))  # parses, validates
    load_before = os.getloadavg()
    result = run_oracle(args.episodes, args.actuators, args.workers, args.seed, args.num_envs, args.replay,
                        args.episode_steps, memoryless=args.memoryless, fmu_mapping=args.fmu_map, machine=machine)
    result["command"] = " ".join(["python -m fidelity.exudyn", *(sys.argv[1:] if argv is None else argv)])
    result["load_average_before"], result["load_average_after"] = list(load_before), list(os.getloadavg())

    emit_json(result, args.json, echo=args.print_json)
    if not args.print_json:
        print(oracle_summary(result) + (f"\nwrote {args.json}" if args.json is not None else ""))


if __name__ == "__main__":
    main()
