"""The environments the trainer and evaluator use, behind the rsl-rl ``VecEnv`` interface (no physics here)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import torch
from rsl_rl.env import VecEnv

from fidelity.env import ROUGH_TERRAIN_CUBES, Randomization
from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import SimOptions
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.start_states import StartStates, record_start_states


def make_training_env(num_envs: int, device: str, task_cfg, seed: int, domain_randomization: bool = False,
                      actuator_randomization: bool = False, dr_max_incline_deg: float | None = None,
                      actuators: str = "servo", spec: ForwarderSpec = DEFAULT_SPEC,
                      hydraulic_randomization: bool = False):
    """The low-fidelity mujoco-warp environment; ``domain_randomization`` enables the DR ranges (scene),
    ``actuator_randomization`` the slow-actuator ranges (:data:`ACTUATOR_DR`); both may be combined.
    ``dr_max_incline_deg`` narrows the DR's machine inclination range to [0, this] (0: level machine).
    ``actuators``: ``servo`` (the joint position servos) or ``hydraulic`` (the crane's hydraulic functions,
    :mod:`fidelity.lowfi.hydraulics`; the slow-actuator ranges stand in for them and are refused with them).
    ``spec``: the machine (:attr:`fidelity.machine.Machine.spec`). ``hydraulic_randomization``: the hydraulic
    parameter ranges (:data:`HYDRAULIC_DR`; hydraulic actuators only)."""
    if hydraulic_randomization and actuators != "hydraulic":
        raise ValueError("hydraulic parameter randomization needs the hydraulic actuators")
    if actuator_randomization and actuators != "servo":
        raise ValueError("slow-actuator randomization stands in for hydraulics in the servo env; the hydraulic "
                         "actuators do not take it")
    rand = _dr() if domain_randomization else Randomization()
    if domain_randomization and dr_max_incline_deg is not None:
        if not 0.0 <= dr_max_incline_deg <= rand.incline_deg[1]:
            raise ValueError(f"dr_max_incline_deg {dr_max_incline_deg} outside [0, {rand.incline_deg[1]}]")
        rand = replace(rand, incline_deg=(0.0, dr_max_incline_deg))
    if actuator_randomization:
        rand = replace(rand, nominal_fraction=max(rand.nominal_fraction, ACTUATOR_DR["nominal_fraction"]),
                       **{k: v for k, v in ACTUATOR_DR.items() if k != "nominal_fraction"})
    if hydraulic_randomization:
        rand = replace(rand, nominal_fraction=max(rand.nominal_fraction, HYDRAULIC_DR["nominal_fraction"]),
                       **{k: v for k, v in HYDRAULIC_DR.items() if k != "nominal_fraction"})
    # DR trains on rough ground too: the model then carries terrain cubes (same count as the rough-terrain test)
    options = SimOptions(rough_cubes=ROUGH_TERRAIN_CUBES) if domain_randomization else None
    return make_env(num_envs, device=device, task_config=task_cfg, seed=seed, randomization=rand, options=options,
                    actuators=actuators, spec=spec)


#: Slow-actuator randomization for hydraulic transfer: each crane function's servo set-point moves at a random
#: 0.35–1.0 × the action speed and lags by 0–0.2 s, the low-fidelity stand-in for flow-limited valves and a shared
#: pump (speed matters more than lag; measurements in docs/results.md and CHANGELOG.md). 30 % of the worlds keep
#: the ideal servo.
ACTUATOR_DR = {"actuator_rate_scale": (0.35, 1.0), "actuator_lag_s": (0.0, 0.2), "nominal_fraction": 0.3}

#: Hydraulic parameter randomization (factors on the spec machine's values, one draw per world and reset): a pump
#: that delivers 70–110 % of its rated flow (engine speed), a load-sensing margin of 75–125 %, an effective oil
#: bulk modulus of 50–120 % (entrained air, temperature), valve spools at 50–150 % of their bandwidth and 0.5–2 ×
#: the actuators' friction (seals, temperature). 30 % of the worlds keep the nominal machine.
HYDRAULIC_DR = {"pump_flow_scale": (0.7, 1.1), "margin_pressure_scale": (0.75, 1.25),
                "oil_bulk_modulus_scale": (0.5, 1.2), "valve_bandwidth_scale": (0.5, 1.5),
                "hydraulic_friction_scale": (0.5, 2.0), "nominal_fraction": 0.3}


def _dr():
    return Randomization(log_radius_scale=(0.5, 1.5), log_length_scale=(0.8, 1.2), log_density_scale=(0.8, 1.2),
                         friction_scale=(0.6, 1.3), ground_z_m=(0.0, 1.0), incline_deg=(0.0, 10.0),
                         rough_height_m=(0.0, 0.3), nominal_fraction=0.3)


def attach_start_states(env, episodes: int, fraction: float, path, phase: str = "grasp") -> dict:
    """Restart ``fraction`` of ``env``'s episodes from scripted-oracle states (:mod:`fidelity.start_states`) of
    ``phase`` (``grasp``: at the log, not yet lifted; ``all``): recorded in ``episodes`` nominal episodes and saved
    to ``path``, or read from ``path`` when it exists (a resumed run keeps its states). Returns what was recorded,
    for the run's metadata."""
    path = Path(path)
    info_path = path.with_suffix(".json")
    if path.exists():
        states = StartStates.load(path)
        info = {**(json.loads(info_path.read_text()) if info_path.exists() else {}), "loaded_from": path.name}
    else:
        states, info = record_start_states(env, episodes)
        states.save(path)
        info_path.write_text(json.dumps(info, indent=2))
    recorded = len(states)
    states = states.phase(phase)
    env.use_start_states(states, fraction)
    env.reset()  # the first episodes follow the mixture too
    return {**info, "recorded_states": recorded, "states": len(states), "phase": phase, "fraction": fraction,
            "requested_episodes": episodes}


class RewardScaledEnv(VecEnv):
    """Passes everything through but multiplies rewards by ``scale`` (PPO value-loss conditioning)."""

    def __init__(self, env: VecEnv, scale: float) -> None:
        self.env, self.scale = env, scale
        self.num_envs, self.num_actions = env.num_envs, env.num_actions
        self.max_episode_length, self.device, self.cfg = env.max_episode_length, env.device, env.cfg

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value

    def get_observations(self):
        return self.env.get_observations()

    def step(self, actions):
        obs, rew, done, extras = self.env.step(actions)
        return obs, rew * self.scale, done, extras
