"""Seeded policy evaluation on any :class:`fidelity.env.LogLoadingEnv` (low-fi mujoco-warp / C MuJoCo or Exudyn).

:func:`run_episodes` plays ``episodes`` episodes with the deterministic policy through the shared runner
:func:`fidelity.episodes.run_episodes` and returns the result schema
(:meth:`fidelity.episodes.EpisodeResult.to_dict`: both success criteria with Wilson 95 % CIs, mean time to success,
failure reasons, peak chamber pressures, hydraulic energy per loaded log with a bootstrap 95 % interval over the
episodes, real-time factor) plus the traces of the first batch (grapple path of every world, qpos and chamber
pressures of world 0) for plots, videos and the grapple-path comparison between fidelities.

Hydraulic energy: the pump energy of every coupling step, summed per control period by the Exudyn world
(``ExudynVecSim.energy()``), summed over the scored episodes and divided by the number of loaded logs.
"""

from __future__ import annotations

import numpy as np

from fidelity.episodes import FUNCTIONS, energy_per_log_interval  # noqa: F401 - imported from here by callers
from fidelity.episodes import run_episodes as play


def run_episodes(env, policy, episodes: int, hydraulic: bool | None = None, progress=None) -> tuple[dict, dict]:
    """Play ``episodes`` seeded episodes (the env's generator decides the initial states; every batch resets the
    env). Returns ``(metrics, traces)``: the result schema of the scored episodes and the first batch's traces
    (``p_gb``, ``qpos``, ``pressures``, ``dt``; :func:`fidelity.episodes.run_episodes`). ``hydraulic``: read
    pressures and energy (None: where the simulator reports them). ``progress``: called as
    ``progress(episodes_done, episodes, paper_success_rate)`` after each batch."""
    env.set_stage(env.cfg.num_stages - 1)
    report = None if progress is None else (lambda s: progress(s.episodes, episodes, s.paper / s.episodes))
    result = play(env, policy, episodes, hydraulic=hydraulic, traces=True, progress=report)
    return result.to_dict(), result.traces


def path_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Time-aligned RMSE (m) between two grapple paths (…, T, 3) over the common length."""
    n = min(a.shape[-2], b.shape[-2])
    m = min(a.shape[0], b.shape[0]) if a.ndim == 3 else None
    a, b = (a[:m, :n], b[:m, :n]) if m else (a[:n], b[:n])
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))
