"""Seeded policy evaluation on any :class:`fidelity.env.LogLoadingEnv` (low-fi mujoco-warp / C MuJoCo or Exudyn).

:func:`run_episodes` plays ``episodes`` episodes with the deterministic policy in batches of ``env.num_envs``
worlds and returns the metrics of the transfer report (both success criteria with Wilson 95 % CIs, cycle time,
failure reasons, peak chamber pressures, hydraulic energy per loaded log with a bootstrap 95 % interval over the
episodes, real-time factor) plus traces of the
first batch (grapple path of every world, qpos and chamber pressures of world 0) for plots, videos and the
grapple-path comparison between fidelities.

Hydraulic energy: the pump energy of every coupling step, summed per control period by the Exudyn world
(``ExudynVecSim.energy()``), summed over the episodes and divided by the number of loaded logs.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from fidelity.task import FAILURE_REASONS, wilson_interval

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
    ``pressures`` (T, 2, 6) Pa of world 0 of the first batch (``None`` without hydraulics), ``dt``."""
    n_env, T = env.num_envs, env.max_episode_length
    dt = env.cfg.control_dt_s
    if hydraulic is None:
        act = getattr(getattr(env.sim, "cfg", None), "actuation", None)
        hydraulic = act is not None and act.backend != "ideal"
    env.set_stage(env.cfg.num_stages - 1)
    counts = {k: 0 for k in FAILURE_REASONS}
    n_paper = n_strict = n_total = n_nan = n_solver = 0
    times: list[float] = []
    peak = np.zeros((2, 6))
    energy_j, energy_ok = 0.0, True
    episode_energy_j: list[float] = []  # per episode, with its paper success: the energy interval
    episode_loaded: list[bool] = []
    traces: dict = {"dt": dt}
    t0 = time.time()
    with torch.inference_mode():
        while n_total < episodes:
            obs = env.reset()
            first = torch.full((n_env,), -1.0)
            rec = n_total == 0
            p_gb, qpos, press = [], [], []
            take = min(n_env, episodes - n_total)
            batch_energy_j = np.zeros(take)
            for k in range(T):
                if rec:
                    p_gb.append(env.sim.state().p_gb.detach().cpu().numpy().copy())
                    if hasattr(env.sim, "qpos"):
                        qpos.append(env.sim.qpos()[0].detach().cpu().numpy().astype(np.float64).copy())
                obs, _, done, extras = env.step(policy(obs))
                n_solver += len(extras.get("solver_failures", []))
                if hydraulic:
                    p = env.sim.pressures() if k < T - 1 else None
                    if p is not None:
                        peak = np.maximum(peak, p[:take].max(axis=0))
                        if rec:
                            press.append(p[0].copy())
                    ej = _period_energy_j(env)
                    if ej is None:
                        energy_ok = False
                    else:
                        energy_j += float(ej[:take].sum())
                        batch_energy_j += ej[:take]
                if k < T - 1:
                    ok = env.task.success_paper(env.sim.state()).cpu() & (first < 0)
                    first = torch.where(ok, torch.full_like(first, (k + 1) * dt), first)
            out = env.last_outcome
            paper, strict = out["success_paper"][:take].cpu(), out["success_strict"][:take].cpu()
            n_paper += int(paper.sum())
            n_strict += int(strict.sum())
            episode_energy_j += batch_energy_j.tolist()
            episode_loaded += paper.tolist()
            nan = out["nan_reset"][:take].cpu()
            n_nan += int(nan.sum())
            for i, name in enumerate(FAILURE_REASONS):
                counts[name] += int(((out["reason"][:take].cpu() == i) & ~nan).sum())
            f = first[:take]
            times += f[paper & (f > 0)].tolist()
            if rec:
                traces["p_gb"] = np.stack(p_gb, axis=1)  # (N, T, 3)
                traces["qpos"] = np.stack(qpos) if qpos else None
                traces["pressures"] = np.stack(press) if press else None
            n_total += take
            if progress is not None:
                progress(n_total, episodes, n_paper / n_total)
    wall = time.time() - t0
    sim_s = n_total * T * dt
    metrics = {
        "episodes": n_total, "episode_steps": T,
        "success_rate_paper": n_paper / n_total, "success_rate_strict": n_strict / n_total,
        "ci95_paper": list(wilson_interval(n_paper, n_total)), "ci95_strict": list(wilson_interval(n_strict, n_total)),
        "mean_cycle_time_s": sum(times) / len(times) if times else None,
        "failure_reasons": counts, "nan_resets": n_nan, "solver_failures": n_solver,
        "peak_pressure_pa": ({f"{fn}_{ch}": float(peak[c, j]) for j, fn in enumerate(FUNCTIONS)
                              for c, ch in enumerate("AB")} if hydraulic else None),
        "peak_pressure_max_pa": float(peak.max()) if hydraulic else None,
        "hydraulic_energy_j": energy_j if hydraulic and energy_ok else None,
        "hydraulic_energy_per_loaded_log_j": (energy_j / n_paper if hydraulic and energy_ok and n_paper else None),
        "ci95_hydraulic_energy_per_loaded_log_j": (energy_per_log_interval(episode_energy_j, episode_loaded)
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
