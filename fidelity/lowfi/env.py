"""The low-fidelity environment: :class:`fidelity.env.LogLoadingEnv` over a MuJoCo backend (mujoco-warp or C-MuJoCo)."""

from __future__ import annotations

from dataclasses import replace

from fidelity.env import LogLoadingEnv, Randomization
from fidelity.lowfi import mjcf
from fidelity.lowfi.hydraulics.crane import HydraulicDriveConfig
from fidelity.lowfi.mjc import MjCSim
from fidelity.lowfi.mjwarp import ACTUATORS, MjWarpSim
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import TaskConfig, TaskError
from infra.host import configure_torch_threads


def make_env(num_envs: int, device: str = "cpu", backend: str = "mjwarp", task_config: TaskConfig = TaskConfig(),
             seed: int = 0, randomization: Randomization = Randomization(), spec: ForwarderSpec = DEFAULT_SPEC,
             options: mjcf.SimOptions | None = None, actuators: str = "servo",
             hydraulic: HydraulicDriveConfig | None = None) -> LogLoadingEnv:
    """Build a :class:`LogLoadingEnv` on ``mjwarp`` (cpu or cuda) or the C-MuJoCo reference ``mjc`` backend.
    ``actuators``: ``servo`` (the spec's joint position servos) or ``hydraulic`` (the crane's hydraulic functions,
    mjwarp only; ``hydraulic``: their settings, default :class:`HydraulicDriveConfig`)."""
    if num_envs <= 0:
        raise TaskError(f"num_envs must be positive, got {num_envs}")
    if actuators not in ACTUATORS:
        raise TaskError(f"unknown actuators {actuators!r}; choose one of {ACTUATORS}")
    if hydraulic is not None and actuators != "hydraulic":
        raise TaskError("hydraulic drive settings need actuators='hydraulic'")
    if actuators != "servo" and backend != "mjwarp":
        raise TaskError(f"{actuators} actuators run on the mjwarp backend only, not {backend!r}")
    if randomization.randomizes_hydraulics:
        if actuators != "hydraulic":
            raise TaskError("hydraulic parameter randomization needs actuators='hydraulic'")
        hydraulic = replace(hydraulic or HydraulicDriveConfig(), per_world_params=True)
    configure_torch_threads(device)
    options = options or mjcf.SimOptions()
    timing = dict(physics_dt_s=task_config.physics_dt_s, substeps=task_config.physics_steps_per_control)
    if backend == "mjwarp":
        sim = MjWarpSim(num_envs, device=device, spec=spec, options=options, actuators=actuators,
                        hydraulic=hydraulic, **timing)
    elif backend == "mjc":
        if device != "cpu":
            raise TaskError("the C-MuJoCo backend runs on the CPU only (device='cpu')")
        sim = MjCSim(num_envs, spec=spec, options=options, **timing)
    else:
        raise TaskError(f"unknown backend {backend!r}; choose 'mjwarp' or 'mjc'")
    return LogLoadingEnv(sim, task_config, seed=seed, randomization=randomization, spec=spec)
