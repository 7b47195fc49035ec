"""Seeded policy evaluation on any :class:`fidelity.env.LogLoadingEnv` (low-fi mujoco-warp / C MuJoCo or Exudyn).

:func:`run_episodes` plays ``episodes`` episodes with the deterministic policy in batches of ``env.num_envs``
worlds and returns the metrics of the transfer report (both success criteria with Wilson 95 % CIs, cycle time,
failure reasons, peak chamber pressures, hydraulic energy per loaded log with a bootstrap 95 % interval over the
episodes, real-time factor) plus traces of the
first batch (grapple path of every world, qpos and chamber pressures of world 0) for plots, videos and the
grapple-path comparison between fidelities.

Outcomes, success rates, solver failures, energy and pressures are those of the scored episodes
(:mod:`fidelity.episodes`): every world plays one scored episode per batch, ending at its first timeout or solver
failure; what a world plays after its reset within the batch is not scored.

Hydraulic energy: the pump energy of every coupling step, summed per control period by the Exudyn world
(``ExudynVecSim.energy()``), summed over the scored episodes and divided by the number of loaded logs.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from fidelity.episodes import SOLVER_FAILURE, EpisodeScorer
from fidelity.task import wilson_interval

FUNCTIONS = ("slew", "boom_lift", "jib_tilt", "telescope", "rotator", "grapple")


def _period_energy_j(env) -> np.ndarray | None:
    """(N,) hydraulic pump energy of the last control period of each Exudyn world (J), or None if not exposed or
    not available (an FMU function without a pump power)."""
    energy = getattr(env.sim, "energy", None)
    e = None if energy is None else energy()
    return None if e is None else np.asarray(e)


def run_episodes(env, policy, episodes: int, hydraulic: bool | None = None, progress=None) -> tuple[dict, dict]:
    """Play ``episodes`` seeded episodes (the env's generator decides the initial states). Returns
    ``(metrics, traces)``; ``traces`` holds ``p_gb`` (N, T, 3) of the first batch, ``qpos`` (T, nq) and
    ``pressures`` (T, 2, 6) Pa of world 0 of the first batch (``None`` without hydraulics), ``dt``. The metrics
    are those of the scored episodes (:class:`fidelity.episodes.EpisodeScorer`): ``failure_reasons`` over
    :data:`fidelity.episodes.OUTCOMES`, ``nan_resets`` and ``solver_failures`` both the scored episodes ended by a
    solver failure, energy and peak pressures of the scored episodes only."""
    n_env, T = env.num_envs, env.max_episode_length
    dt = env.cfg.control_dt_s
    if hydraulic is None:
        act = getattr(getattr(env.sim, "cfg", None), "actuation", None)
        hydraulic = act is not None and act.backend != "ideal"
    env.set_stage(env.cfg.num_stages - 1)
    energy_ok = True
    traces: dict = {"dt": dt}
    t0 = time.time()
    with torch.inference_mode(), EpisodeScorer(env) as score:
        while score.episodes < episodes:
            obs = env.reset()
            rec = score.episodes == 0
            p_gb, qpos, press = [], [], []
            score.start_batch(min(n_env, episodes - score.episodes))
            for k in range(T):
                if rec:
                    p_gb.append(env.sim.state().p_gb.detach().cpu().numpy().copy())
                    if hasattr(env.sim, "qpos"):
                        qpos.append(env.sim.qpos()[0].detach().cpu().numpy().astype(np.float64).copy())
                obs, _, done, extras = env.step(policy(obs))
                p = ej = None
                if hydraulic:
                    p = env.sim.pressures()
                    if rec and k < T - 1:  # the last step's state is the next episode's reset state
                        press.append(p[0].copy())
                    ej = _period_energy_j(env)
                    energy_ok = energy_ok and ej is not None
                score.step(done, extras, energy_j=ej, pressures_pa=p)
            score.end_batch()
            if rec:
                traces["p_gb"] = np.stack(p_gb, axis=1)  # (N, T, 3)
                traces["qpos"] = np.stack(qpos) if qpos else None
                traces["pressures"] = np.stack(press) if press else None
            if progress is not None:
                progress(score.episodes, episodes, score.paper / score.episodes)
    wall = time.time() - t0
    n_paper, n_strict, n_total = score.paper, score.strict, score.episodes
    energy_j, peak, times = score.energy_j, score.peak_pa, score.times_s
    sim_s = n_total * T * dt
    metrics = {
        "episodes": n_total, "episode_steps": T,
        "success_rate_paper": n_paper / n_total, "success_rate_strict": n_strict / n_total,
        "ci95_paper": list(wilson_interval(n_paper, n_total)), "ci95_strict": list(wilson_interval(n_strict, n_total)),
        "mean_cycle_time_s": sum(times) / len(times) if times else None,
        "failure_reasons": score.counts, "nan_resets": score.counts[SOLVER_FAILURE],
        "solver_failures": score.counts[SOLVER_FAILURE],
        "peak_pressure_pa": ({f"{fn}_{ch}": float(peak[c, j]) for j, fn in enumerate(FUNCTIONS)
                              for c, ch in enumerate("AB")} if hydraulic else None),
        "peak_pressure_max_pa": float(peak.max()) if hydraulic else None,
        "hydraulic_energy_j": energy_j if hydraulic and energy_ok else None,
        "hydraulic_energy_per_loaded_log_j": (energy_j / n_paper if hydraulic and energy_ok and n_paper else None),
        "ci95_hydraulic_energy_per_loaded_log_j": (energy_per_log_interval(score.episode_energy_j, score.episode_paper)
                                                   if hydraulic and energy_ok and n_paper else None),
        "wall_time_s": wall, "simulated_s": sim_s, "real_time_factor": sim_s / wall if wall > 0 else None,
    }
    return metrics, traces


def energy_per_log_interval(energy_j, loaded, level: float = 0.95, resamples: int = 2000,
                            seed: int = 0) -> list[float] | None:
    """Percentile-bootstrap interval (J) of the energy per loaded log, ``sum(energy) / sum(loaded)``, resampling
    the episodes (``energy_j``: each episode's hydraulic energy, ``loaded``: whether it loaded its log by the paper
    criterion); resamples without a loaded log are dropped. Seeded, so a report recomputes the same interval.
    None with no loaded log."""
    e = np.asarray(energy_j, dtype=float)
    ok = np.asarray(loaded, dtype=float)
    if e.size == 0 or ok.sum() == 0:
        return None
    idx = np.random.default_rng(seed).integers(0, e.size, size=(resamples, e.size))
    logs = ok[idx].sum(axis=1)
    ratios = e[idx].sum(axis=1)[logs > 0] / logs[logs > 0]
    tail = 50.0 * (1.0 - level)
    return [float(np.percentile(ratios, tail)), float(np.percentile(ratios, 100.0 - tail))]


def path_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Time-aligned RMSE (m) between two grapple paths (…, T, 3) over the common length."""
    n = min(a.shape[-2], b.shape[-2])
    m = min(a.shape[0], b.shape[0]) if a.ndim == 3 else None
    a, b = (a[:m, :n], b[:m, :n]) if m else (a[:n], b[:n])
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))
