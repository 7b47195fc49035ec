"""The batched log-loading environment (rsl-rl-lib 5.x ``VecEnv``) over a low-fidelity simulator backend.

``step`` applies the paper's action mapping, advances one control period (0.09 s), computes rewards, ends
episodes on timeout (or on a NaN/overflow world, which is reset and counted), auto-resets ended worlds and
returns fresh observation tensors.
"""

from __future__ import annotations

import math
from contextlib import nullcontext
from dataclasses import dataclass, fields

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from fidelity.backend import HYDRAULIC_SCALES, SimBackend, WorldParams
from fidelity.episodes import reports_hydraulics
from fidelity.spec import DEFAULT_SPEC, ForwarderSpec
from fidelity.task import FAILURE_REASONS, OBS_DIM, LogLoadingTask, TaskConfig, TaskError

ROUGH_TERRAIN_CUBES = 24  # terrain cubes of a rough-ground model (DR training and the rough-terrain test)


@dataclass(frozen=True)
class Randomization:
    """Per-world physical randomization sampled at every reset (all off = the paper's nominal scene).

    Scales are uniform ranges around the spec value; ``ground_z_m`` the height of the ground the log lies on;
    ``rough_height_m`` the top height range of terrain cubes (needs a model built with ``rough_cubes`` > 0);
    ``incline_deg`` the machine roll/pitch range (applied as tilted gravity); ``nominal_fraction`` the share of
    worlds reset to the nominal scene instead (flat ground, spec log), so a randomized policy keeps seeing it.
    ``pump_flow_scale`` … ``hydraulic_friction_scale``: ranges of the factors on the hydraulic model's pump flow
    limit, load-sensing margin, oil bulk modulus, valve spool bandwidth and actuator friction
    (:data:`~fidelity.backend.HYDRAULIC_SCALES`), one draw per world and parameter; they need a simulator with
    per-world hydraulic parameters (the mujoco-warp hydraulic actuators).
    """

    log_radius_scale: tuple[float, float] = (1.0, 1.0)
    log_length_scale: tuple[float, float] = (1.0, 1.0)
    log_density_scale: tuple[float, float] = (1.0, 1.0)
    friction_scale: tuple[float, float] = (1.0, 1.0)
    ground_z_m: tuple[float, float] = (0.0, 0.0)
    rough_height_m: tuple[float, float] = (0.0, 0.0)
    incline_deg: tuple[float, float] = (0.0, 0.0)
    actuator_rate_scale: tuple[float, float] = (1.0, 1.0)
    actuator_lag_s: tuple[float, float] = (0.0, 0.0)
    pump_flow_scale: tuple[float, float] = (1.0, 1.0)
    margin_pressure_scale: tuple[float, float] = (1.0, 1.0)
    oil_bulk_modulus_scale: tuple[float, float] = (1.0, 1.0)
    valve_bandwidth_scale: tuple[float, float] = (1.0, 1.0)
    hydraulic_friction_scale: tuple[float, float] = (1.0, 1.0)
    nominal_fraction: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = self.actuator_rate_scale
        if not 0.0 < lo <= hi <= 1.0:
            raise TaskError(f"actuator_rate_scale {self.actuator_rate_scale} must satisfy 0 < low <= high <= 1")
        lo, hi = self.actuator_lag_s
        if not 0.0 <= lo <= hi <= 2.0:
            raise TaskError(f"actuator_lag_s {self.actuator_lag_s} must satisfy 0 <= low <= high <= 2 s")
        if not 0.0 <= self.nominal_fraction <= 1.0:
            raise TaskError(f"nominal_fraction {self.nominal_fraction} must lie in [0, 1]")
        for name in self.HYDRAULIC_FIELDS:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
                raise TaskError(f"{name} {getattr(self, name)} must satisfy 0 < low <= high (finite)")

    #: the fields of the hydraulic factors, in :data:`~fidelity.backend.HYDRAULIC_SCALES` order
    HYDRAULIC_FIELDS = tuple(f"{name}_scale" for name in HYDRAULIC_SCALES)

    @property
    def randomizes_hydraulics(self) -> bool:
        """Whether any hydraulic factor range differs from (1, 1)."""
        return any(getattr(self, name) != (1.0, 1.0) for name in self.HYDRAULIC_FIELDS)

    @property
    def is_nominal(self) -> bool:
        """Every field at its default (scales 1, offsets 0). Compared per field: a ground at 1.0 m is not nominal."""
        return all(getattr(self, f.name) == f.default for f in fields(self))

    def sample(self, spec: ForwarderSpec, n: int, device: torch.device, gen: torch.Generator,
               rough_cubes: int, log_xy: torch.Tensor | None = None) -> WorldParams:
        def uni(lo_hi, size=(n,)):
            lo, hi = lo_hi
            return lo + (hi - lo) * torch.rand(size, generator=gen, device=device)

        p = WorldParams.nominal(spec, n, device)
        p.log_radius_m = p.log_radius_m * uni(self.log_radius_scale)
        p.log_length_m = p.log_length_m * uni(self.log_length_scale)
        p.log_density_kg_m3 = p.log_density_kg_m3 * uni(self.log_density_scale)
        p.friction_scale = uni(self.friction_scale)
        p.ground_z_m = uni(self.ground_z_m)
        roll = uni(self.incline_deg) * math.pi / 180 * torch.where(uni((0, 1)) < 0.5, -1.0, 1.0)
        pitch = uni(self.incline_deg) * math.pi / 180 * torch.where(uni((0, 1)) < 0.5, -1.0, 1.0)
        g = 9.81
        p.gravity_m_s2 = torch.stack([g * torch.sin(pitch), -g * torch.sin(roll) * torch.cos(pitch),
                                      -g * torch.cos(roll) * torch.cos(pitch)], dim=1)
        # one draw per crane function; the two jaws (j8, j9) are one grapple function
        fn = (0, 1, 2, 3, 4, 5, 5)
        p.actuator_rate_scale = uni(self.actuator_rate_scale, (n, 6))[:, fn]
        p.actuator_lag_s = uni(self.actuator_lag_s, (n, 6))[:, fn]
        if self.randomizes_hydraulics:  # drawn only then: the other ranges' draws stay those of a seed as before
            p.hydraulic_scale = torch.stack([uni(getattr(self, name)) for name in self.HYDRAULIC_FIELDS], dim=1)
        if rough_cubes:
            # cubes scattered over both log areas: heights above the ground, the log lies on top of them
            side = torch.where(torch.rand((n, rough_cubes), generator=gen, device=device) < 0.5, -1.0, 1.0)
            x = uni((0.5, 5.0), (n, rough_cubes))
            y = side * uni((2.6, 5.4), (n, rough_cubes))
            p.rough_xy_m = torch.stack([x, y], dim=-1)
            p.rough_top_m = p.ground_z_m[:, None] + uni(self.rough_height_m, (n, rough_cubes))
        if self.nominal_fraction > 0:
            keep = torch.rand((n,), generator=gen, device=device) < self.nominal_fraction
            nom = WorldParams.nominal(spec, n, device)
            p = nom.where(keep, p)  # every per-world parameter the nominal scene defines (it has no cubes)
            if rough_cubes:  # cubes flush with the (nominal) ground: flat terrain
                p.rough_top_m = torch.where(keep[:, None], nom.ground_z_m[:, None], p.rough_top_m)
        return p


class LogLoadingEnv(VecEnv):
    """rsl-rl VecEnv of the paper's log-loading task. Observation groups: ``policy`` and ``critic`` (same 53)."""

    def __init__(self, sim: SimBackend, task_config: TaskConfig = TaskConfig(), seed: int = 0,
                 randomization: Randomization = Randomization(), spec: ForwarderSpec = DEFAULT_SPEC) -> None:
        self.sim, self.spec = sim, spec
        self.num_envs = sim.num_worlds
        self.num_actions = 6
        self.num_obs = OBS_DIM
        self.device = sim.device
        self.max_episode_length = task_config.episode_steps
        self.cfg = task_config
        self.randomization = randomization
        hyd = getattr(sim, "hydraulics", None)
        if randomization.randomizes_hydraulics and not getattr(getattr(hyd, "circuit", None), "per_world", False):
            raise TaskError("hydraulic parameter randomization needs a simulator with per-world hydraulic parameters "
                            "(mujoco-warp with actuators='hydraulic'; make_env builds it so)")
        self.task = LogLoadingTask(self.num_envs, self.device, task_config, spec)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.bad_check_interval = 1 if self.device.type == "cpu" else 16
        self._steps = 0
        self._pending_bad = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self.goal = torch.zeros(self.num_envs, 7, device=self.device)
        self.servo_goal = torch.zeros(self.num_envs, 7, device=self.device)  # what the simulator's servos track
        self._ideal_actuators_everywhere = (randomization.actuator_rate_scale == (1.0, 1.0)
                                            and randomization.actuator_lag_s == (0.0, 0.0))
        self._nan_resets = torch.zeros((), dtype=torch.long, device=self.device)  # see nan_resets
        self._rough = len(sim.index.rough_geoms)
        self.params = WorldParams.nominal(spec, self.num_envs, self.device)
        self.last_terms: dict[str, torch.Tensor] = {}
        self.start_states = None  # see use_start_states
        self.start_state_fraction = 0.0
        self.from_start_state = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        # device copy of the index: a host index array would be copied to the GPU (a synchronizing copy) per reset
        self._active_qpos = torch.as_tensor(sim.index.active_qpos, device=self.device)
        with self._stream():
            self._reset_worlds(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
            state = self.sim.state()
            self._q = state.q
            self._obs = self.task.observation(state)
        # refuse a simulator without hydraulics before any step (ideal drives report 0 J and 0 Pa)
        if self.task.needs_hydraulics:
            if not reports_hydraulics(self):
                what = "pump energy" if self.task.needs_energy else "chamber pressures"
                raise TaskError(f"reward variant {self.task.cfg.reward_variant!r} needs the {what}; this "
                                "simulator has no hydraulics (use hydraulic actuators)")
            if self.task.needs_energy:
                self._period_energy()

    def _stream(self):
        on_stream = getattr(self.sim, "on_stream", None)
        if on_stream is None:
            return nullcontext()
        return on_stream()

    # ------------------------------------------------------------------ VecEnv
    def get_observations(self) -> TensorDict:
        obs = self._obs.clone()
        return TensorDict({"policy": obs, "critic": obs}, batch_size=[self.num_envs], device=self.device)

    def reset(self, seed: int | None = None) -> TensorDict:
        """Start a new episode in every world. ``seed``: re-seed the env's generator first, so the episodes
        (initial states, randomization draws, later auto-resets) are those of an env built with ``seed=seed``,
        whatever ran before; ``None`` continues the generator's stream."""
        if seed is not None:
            self.generator.manual_seed(int(seed))
        with self._stream():
            self._steps = 0
            self._pending_bad.zero_()
            self._reset_worlds(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
            state = self.sim.state()
            self._q = state.q
            self._obs = self.task.observation(state)
        return self.get_observations()

    def step(self, actions: torch.Tensor):
        with self._stream():
            return self._step(actions)

    def _step(self, actions: torch.Tensor):
        """One control step. Timeouts are known on the host (episode lengths are mirrored there); broken worlds are
        flagged on the device and read back every ``bad_check_interval`` steps, the only synchronizing read. A broken
        world's episode ends at the next such check or at its timeout, whichever comes first (its reward is 0 from
        the step it broke; a timeout of a broken world is not bootstrapped)."""
        actions = actions.to(self.device)
        self.goal = self.task.action_to_goal(actions, self.goal, self._q)
        self.servo_goal = self._actuated(self.goal)
        self.sim.set_goals(self.servo_goal)
        self.sim.step()
        state = self.sim.state()
        reward, terms = self.task.update(state, self._period_energy() if self.task.needs_energy else None,
                                         self._pressures() if self.task.needs_pressures else None)
        self.last_terms = terms
        self._episode_length += 1
        self._len_host += 1
        self._steps += 1
        self._pending_bad |= self.sim.bad_worlds()
        time_out_host = self._len_host >= self.max_episode_length
        done_host = time_out_host
        any_ok = None  # whether a non-broken episode timed out (known on the host at checks only)
        if self._steps % self.bad_check_interval == 0:
            bad_host = self._pending_bad.cpu()
            done_host = time_out_host | bad_host
            any_ok = bool((time_out_host & ~bad_host).any())
        to_dev = dict(device=self.device, non_blocking=True)
        bad = self._pending_bad
        time_out = time_out_host.to(**to_dev) & ~bad
        reward = torch.where(bad, torch.zeros_like(reward), torch.nan_to_num(reward))
        extras: dict = {"time_outs": time_out, "log": {}}
        means = torch.nan_to_num(torch.stack(list(terms.values()))).mean(dim=1)
        for i, k in enumerate(terms):
            extras["log"][f"/reward/{k}"] = means[i]
        if bool(done_host.any()):
            done = done_host.to(**to_dev)
            bad_done = bad & done  # the broken worlds whose episodes end now
            ok = time_out
            if any_ok is None:  # between checks: a step whose every timeout is a broken world still logs (as 0)
                any_ok = bool(time_out_host.any())
            if self.start_states is not None:
                # training statistics describe the paper's start distribution; restarts from recorded states
                # are reported on their own
                from_state = ok & self.from_start_state
                ok_paper_start = ok & ~self.from_start_state
                n_state, n_paper = torch.stack([from_state.sum(), ok_paper_start.sum()]).tolist()  # one sync
                if n_state:  # logged only when such episodes ended: a step without them must not count as 0
                    extras["log"]["/start_state/success_rate_paper"] = \
                        (self.task.success_paper(state) & from_state).sum() / n_state
                if n_paper:
                    extras["log"].update(self.task.episode_log(state, ok_paper_start))
            elif any_ok:
                extras["log"].update(self.task.episode_log(state, ok))
            self._nan_resets += bad_done.sum()
            extras["log"]["/nan_resets"] = self._nan_resets.float()
            # outcome of the episodes that just ended (valid where last_done_mask), for evaluators
            # the backend's state tensors may be views of simulator memory: keep a copy of the final state
            self.last_done_state, self.last_done_mask = type(state)(*(t.clone() for t in state)), done
            self.last_outcome = {
                "success_paper": self.task.success_paper(state) & ok,
                "success_strict": self.task.success_strict(state) & ok,
                "reason": self.task.failure_reason(state),
                "nan_reset": bad_done,
            }
            self._reset_worlds(done, done_host)
            self._pending_bad &= ~done
            state = self.sim.state()
        else:
            done = torch.zeros_like(bad)
        self._q = state.q
        self._obs = torch.nan_to_num(self.task.observation(state), nan=0.0, posinf=0.0, neginf=0.0)
        obs = self._obs.clone()
        return (TensorDict({"policy": obs, "critic": obs}, batch_size=[self.num_envs], device=self.device),
                reward, done.long(), extras)

    def _period_energy(self) -> torch.Tensor:
        """(N,) pump energy of the last control period (J) on the env's device, for an energy-aware reward."""
        energy = getattr(self.sim, "energy", None)
        e = None if energy is None else energy()
        if e is None:  # e.g. an FMU function that supplies itself and reports no pump power
            raise TaskError(f"reward variant {self.task.cfg.reward_variant!r} needs the pump energy; this simulator "
                            "reports none (use hydraulic actuators)")
        return torch.as_tensor(e, device=self.device, dtype=torch.float32)

    def _pressures(self) -> torch.Tensor:
        """(N, 2, 6) chamber pressures after the last control period (Pa) on the env's device, for a relief-aware
        reward."""
        return torch.as_tensor(self.sim.pressures(), device=self.device, dtype=torch.float32)

    @property
    def nan_resets(self) -> int:
        """Worlds reset because they broke (NaN/Inf, exploding state, buffer overflow) since construction."""
        return int(self._nan_resets)

    def _actuated(self, goal: torch.Tensor) -> torch.Tensor:
        """The servo set-point: the goal itself, or — in worlds with actuator randomization — the goal seen through a
        rate limit (``actuator_rate_scale`` × the spec's action speed) and a first-order lag (``actuator_lag_s``)."""
        if self._ideal_actuators_everywhere:
            return goal
        step = self._servo_step_max
        moved = self.servo_goal + torch.clamp((goal - self.servo_goal) * self._servo_alpha, -step, step)
        return torch.where(self._ideal_actuators[:, None], goal, moved)

    # ------------------------------------------------------------------ episode lengths (mirrored on the host)
    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl assigns random start lengths; keep the host mirror that decides timeouts without a GPU sync
        self._episode_length = value.to(self.device)
        self._len_host = value.detach().cpu().clone()

    # ------------------------------------------------------------------ reset
    def _reset_worlds(self, mask: torch.Tensor, mask_host: torch.Tensor | None = None) -> None:
        if not self.randomization.is_nominal:
            new = self.randomization.sample(self.spec, self.num_envs, self.device, self.generator, self._rough)
            self.params = new.where(mask, self.params)  # the reset worlds get their new draw
            self.sim.apply_params(self.params)
        ground = self.params.ground_z_m
        if self.params.rough_top_m is not None:
            # the log is dropped from above the highest cube so it settles on the rough ground
            ground = torch.maximum(ground, self.params.rough_top_m.max(dim=1).values)
        crane_q, log_pose = self.task.sample_reset(self.generator, self.params.log_radius_m, ground)
        self.sim.reset(mask, crane_q, log_pose)
        self.goal = torch.where(mask[:, None], crane_q[:, self._active_qpos], self.goal)
        self.servo_goal = torch.where(mask[:, None], self.goal, self.servo_goal)
        if not self._ideal_actuators_everywhere:  # the actuator parameters change only here: derive them once
            p = self.params
            self._ideal_actuators = (p.actuator_rate_scale == 1.0).all(dim=1) & (p.actuator_lag_s == 0.0).all(dim=1)
            self._servo_alpha = 1.0 - torch.exp(-self.cfg.control_dt_s / p.actuator_lag_s.clamp_min(1e-6))  # lag 0 → 1
            self._servo_step_max = p.actuator_rate_scale * self.task._step_size.abs()
        self.task.reset_trackers(mask, log_pose[:, 2])
        if self.start_states is not None:
            self._restart_from_states(mask)
        self._episode_length.masked_fill_(mask, 0)
        self._len_host[mask.cpu() if mask_host is None else mask_host] = 0

    # ------------------------------------------------------------------ restarts from recorded states
    def use_start_states(self, states, fraction: float) -> None:
        """From the next reset on, restart each ending episode with probability ``fraction`` from a state drawn
        uniformly from ``states`` (:class:`fidelity.start_states.StartStates`) instead of the paper's reset; the
        restarted episode runs the full episode length. ``states=None`` or ``fraction=0`` turns this off."""
        if states is None or fraction == 0.0:
            self.start_states, self.start_state_fraction = None, 0.0
            self.from_start_state.zero_()
            return
        if not 0.0 < fraction <= 1.0:
            raise TaskError(f"start-state fraction {fraction} must lie in (0, 1]")
        if not self.randomization.is_nominal:
            raise TaskError("restarts from recorded states need the nominal scene (no randomization): a state "
                            "recorded with one log and ground does not fit another")
        m = self.sim.mj_model
        states.check_model(m.nq, m.nv)
        self.start_states, self.start_state_fraction = states.to(self.device), float(fraction)

    def _restart_from_states(self, mask: torch.Tensor) -> None:
        n, dev = self.num_envs, self.device
        pick = mask & (torch.rand(n, generator=self.generator, device=dev) < self.start_state_fraction)
        idx = torch.randint(0, len(self.start_states), (n,), generator=self.generator, device=dev)
        st = self.start_states.select(idx)
        self.sim.set_state(pick, st.qpos, st.qvel, st.goal)
        p1 = pick[:, None]
        self.goal = torch.where(p1, st.goal, self.goal)
        self.servo_goal = torch.where(p1, st.goal, self.servo_goal)
        t = self.task
        t.a_l.copy_(torch.where(pick, st.a_l, t.a_l))
        t.reached.copy_(torch.where(pick, st.reached, t.reached))
        t.grasped.copy_(torch.where(pick, st.grasped, t.grasped))
        t.start_z.copy_(torch.where(pick, st.start_z, t.start_z))
        self.from_start_state.copy_(torch.where(mask, pick, self.from_start_state))

    def set_stage(self, stage: int) -> None:
        """Switch the curriculum stage (reward terms) of the reward configuration."""
        self.task.set_stage(stage)


__all__ = ["LogLoadingEnv", "Randomization", "FAILURE_REASONS"]
