"""The paper's log-loading task in torch, shared by every fidelity (mujoco-warp, C MuJoCo, Exudyn).

A simulator backend provides a :class:`SimState` (world/machine frame, SI units); this module turns it into the
53-value observation, the rewards r1/r2/r3 with weighting factor b, success and per-episode failure reasons,
and samples reset states. Nothing here knows a physics engine.

Observation order (53 values, see :data:`OBSERVATION_LAYOUT`)::

    S_fwd  = [q (7 active joints j1 j2 j3 j4 j7 j8 j9), q̇ (7)]
    S_g    = [p_gb (3), H_gb quaternion w,x,y,z (4), ṗ_gb (3), p_gl (3), p_gr (3)]
    S_l    = [p_l (3), H_l quaternion (4)]
    S_task = [p_unl (3), p_tgt (3), p_gb − p_l (3), p_l − p_unl (3), p_l − p_tgt (3), a_l (1)]

``p_gb`` is the grapple tool-centre point (where a held log's centre sits), ``p_gl``/``p_gr`` the jaw tips,
quaternions have w ≥ 0 (sign ambiguity removed).

Rewards (paper eqs. with the reference code's guards), x(d) = 1/(1 + d²)::

    r1 = x_lgb          r2 = p_lz + b·x_lunl          r3 = b³·x_ltgt² / (|ṗ_lz| + 1)
    reward = Σ(active terms of the current curriculum stage) − 0.1

The paper writes r3 = b³·x_ltgt²/ṗ_lz, singular at rest; the code's |ṗ_lz| + 1 is used.

r3 pays as much for a log held at the target as for one released there, so nothing in the paper's reward pays for
opening the grapple. The reward variants of :data:`REWARD_VARIANTS` add terms to any configuration (the paper's
variant adds none)::

    r4 = b³·x_ltgt²·[in bunk, no jaw touches the log] / (|ṗ_l| + 1)     released at rest in the bunk
    rg = [both jaws touch the log]                                       closing on the log pays before the lift
    re = −energy_weight_per_kj · E_pump / 1 kJ                            the pump energy of the control period
    rr = −relief_weight · #[chamber pressure ≥ p_relief − RELIEF_BAND_PA]  chambers at relief after the period

re and rr need a simulator with hydraulics (the hydraulic actuators of mujoco-warp, Exudyn-hydraulic):
:meth:`LogLoadingTask.update` takes the pump energy as ``energy_j`` and the 12 chamber pressures as ``pressures_pa``;
p_relief is the spec's supply relief setting. Flow over a relief valve does no work on the crane (it heats the oil)
and every arrival at relief is a pressure peak that counts as a load cycle.
a_l = x_ltgt·x_lgb·x_gbtgt, kept as its running maximum over the episode (as the reference code does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch

from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD, ForwarderSpec

# Curriculum configurations: reward terms active in each stage.
REWARD_STAGES: dict[str, tuple[tuple[str, ...], ...]] = {
    "r1+r2+r3": (("r1",), ("r1", "r2"), ("r1", "r2", "r3")),
    "r1r2+r3": (("r1", "r2"), ("r1", "r2", "r3")),
    "r1+r2r3": (("r1",), ("r1", "r2", "r3")),
    "r1r2r3": (("r1", "r2", "r3"),),
}

#: Terms a reward variant adds to a configuration, each with the paper term whose stage it joins (it is active
#: from the first stage where that term is). "paper" is the published reward.
REWARD_VARIANTS: dict[str, dict[str, str]] = {
    "paper": {},
    "release": {"r4": "r3"},
    "grip-release": {"rg": "r1", "r4": "r3"},
    "grip-release-energy": {"rg": "r1", "r4": "r3", "re": "r3"},
    "grip-release-energy-relief": {"rg": "r1", "r4": "r3", "re": "r3", "rr": "r3"},
}
REWARD_TERMS = ("r1", "r2", "r3", "r4", "rg", "re", "rr")
#: Terms computed from the pump energy the simulator reports (``energy_j`` of :meth:`LogLoadingTask.update`).
ENERGY_TERMS = ("re",)
#: Terms computed from the chamber pressures the simulator reports (``pressures_pa`` of :meth:`LogLoadingTask.update`).
PRESSURE_TERMS = ("rr",)
#: A chamber is at relief when its pressure is within this much of the supply's relief setting (Pa): the ideal port
#: relief of the hydraulic core caps a chamber at the setting; the band takes in a sample taken while it settles.
RELIEF_BAND_PA = 0.5e6


def needs_energy(variant: str) -> bool:
    """Whether reward variant ``variant`` has a term computed from the pump energy."""
    return any(t in ENERGY_TERMS for t in REWARD_VARIANTS.get(variant, {}))


def needs_pressures(variant: str) -> bool:
    """Whether reward variant ``variant`` has a term computed from the chamber pressures."""
    return any(t in PRESSURE_TERMS for t in REWARD_VARIANTS.get(variant, {}))


def needs_hydraulics(variant: str) -> bool:
    """Whether reward variant ``variant`` needs a simulator with hydraulics (pump energy or chamber pressures)."""
    return needs_energy(variant) or needs_pressures(variant)


def stage_terms(reward: str, variant: str = "paper") -> tuple[tuple[str, ...], ...]:
    """The reward terms active in each curriculum stage of configuration ``reward`` with ``variant``'s additions."""
    if reward not in REWARD_STAGES:
        raise TaskError(f"unknown reward configuration {reward!r}; choose one of {list(REWARD_STAGES)}")
    if variant not in REWARD_VARIANTS:
        raise TaskError(f"unknown reward variant {variant!r}; choose one of {list(REWARD_VARIANTS)}")
    stages, extra = REWARD_STAGES[reward], REWARD_VARIANTS[variant]
    out = []
    for k, terms in enumerate(stages):
        joined = tuple(t for t, anchor in extra.items() if any(anchor in s for s in stages[: k + 1]))
        out.append(terms + joined)
    return tuple(out)


OBSERVATION_LAYOUT: tuple[tuple[str, int], ...] = (
    ("q", 7), ("qd", 7),
    ("p_gb", 3), ("H_gb", 4), ("v_gb", 3), ("p_gl", 3), ("p_gr", 3),
    ("p_l", 3), ("H_l", 4),
    ("p_unl", 3), ("p_tgt", 3), ("p_gb-p_l", 3), ("p_l-p_unl", 3), ("p_l-p_tgt", 3), ("a_l", 1),
)
OBS_DIM = sum(n for _, n in OBSERVATION_LAYOUT)
NUM_ACTIONS = 6
FAILURE_REASONS = (
    "success", "never_reached", "never_grasped", "pushed_out_of_reach", "dropped", "not_released", "timeout",
)


class TaskError(ValueError):
    """A task configuration that cannot run."""


class SimState(NamedTuple):
    """What a simulator reports after a control step (batch of N worlds, machine frame, SI units)."""

    q: torch.Tensor  # (N, 7) active joint positions, rad / m
    qd: torch.Tensor  # (N, 7) active joint velocities
    p_gb: torch.Tensor  # (N, 3) grapple tool-centre point
    H_gb: torch.Tensor  # (N, 4) grapple body quaternion (w, x, y, z)
    v_gb: torch.Tensor  # (N, 3) tool-centre point velocity
    p_gl: torch.Tensor  # (N, 3) left jaw tip
    p_gr: torch.Tensor  # (N, 3) right jaw tip
    p_l: torch.Tensor  # (N, 3) log centre
    H_l: torch.Tensor  # (N, 4) log quaternion
    v_l: torch.Tensor  # (N, 3) log linear velocity
    w_l: torch.Tensor  # (N, 3) log angular velocity
    jaw_contact: torch.Tensor  # (N, 2) bool: left / right jaw touching the log


@dataclass(frozen=True)
class ResetConfig:
    """Reset randomization (paper's code, restricted to logs the crane can reach).

    The log lies on either side of the machine at ``lateral_m`` from its axis, its centre at ``along_m`` behind
    the slew axis (the range is the part of the paper's 4.5 m band that the crane's ±70° slew and ≈5.9 m
    ground reach cover), yaw uniform in ``yaw_rad``; crane joints uniform within their limits; passive hook
    joints hanging.
    """

    lateral_m: tuple[float, float] = (4.0, 4.0)
    along_m: tuple[float, float] = (1.5, 4.0)
    yaw_rad: tuple[float, float] = (0.1, 3.14)
    drop_height_m: float = 0.005  # log spawned this far above the ground (settles in the first step)


@dataclass(frozen=True)
class TaskConfig:
    """The paper's task: timing, reward configuration, success thresholds.

    physics_dt_s: physics step of the low-fidelity model (paper: 0.03 s); physics_steps_per_control: physics steps
    per action (paper: 3). The action period :attr:`control_dt_s` is derived from the two (paper: 0.09 s) and every
    fidelity takes it from here. episode_steps: 300 control periods (27 s).
    reward: one of :data:`REWARD_STAGES`; reward_variant: one of :data:`REWARD_VARIANTS` (terms added to the
    configuration; "paper" = as published); stage: index of the curriculum stage; weight_b: b (= w).
    energy_weight_per_kj: re's weight, reward per kJ of pump energy in a control period; relief_weight: rr's
    weight, reward per chamber at relief after a control period.
    goal_lead_m: the joint goal may lead the measured joint by at most this much (rad / m, per active
    joint): hydraulic-like anti-windup so a blocked joint does not store a far-away goal. The jaws get more, so
    a closing grapple keeps squeezing a held log.
    """

    reward: str = "r1r2+r3"
    reward_variant: str = "paper"
    stage: int = 0
    weight_b: float = 10.0
    step_penalty: float = 0.1
    physics_dt_s: float = 0.03
    physics_steps_per_control: int = 3
    episode_steps: int = 300
    success_x_ltgt: float = 0.6  # paper: x_ltgt > 0.6  <=>  log centre within 0.8165 m of the target
    reach_distance_m: float = 0.5  # "reached": tool point this close to the log centre at least once
    lift_height_m: float = 0.15  # "grasped": both jaws touch the log and it is this far above its start height
    rest_speed_m_s: float = 0.05  # strict success: log at rest
    rest_spin_rad_s: float = 0.2
    goal_lead: tuple[float, ...] = (0.15, 0.15, 0.15, 0.15, 0.3, 0.6, 0.6)
    energy_weight_per_kj: float = 10.0
    relief_weight: float = 100.0
    reset: ResetConfig = field(default_factory=ResetConfig)

    def __post_init__(self) -> None:
        stage_terms(self.reward, self.reward_variant)  # raises TaskError for an unknown name
        if not 0 <= self.stage < len(REWARD_STAGES[self.reward]):
            raise TaskError(f"reward {self.reward!r} has stages 0..{len(REWARD_STAGES[self.reward]) - 1}, "
                            f"got {self.stage}")
        if self.episode_steps <= 0 or self.physics_steps_per_control <= 0 or not self.physics_dt_s > 0:
            raise TaskError("episode_steps, physics_steps_per_control and physics_dt_s must be positive")
        if len(self.goal_lead) != 7:
            raise TaskError("goal_lead needs 7 values (active joints)")
        for name in ("energy_weight_per_kj", "relief_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise TaskError(f"{name} must be finite and >= 0, got {v}")

    @property
    def control_dt_s(self) -> float:
        """Action period (s) = physics step × physics steps per action."""
        return self.physics_dt_s * self.physics_steps_per_control

    @property
    def num_stages(self) -> int:
        return len(REWARD_STAGES[self.reward])

    @property
    def active_terms(self) -> tuple[str, ...]:
        return stage_terms(self.reward, self.reward_variant)[self.stage]


def distance_score(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """x(d) = 1 / (1 + d²) for the Euclidean distance d between two (N, 3) point sets."""
    return 1.0 / (1.0 + ((a - b) ** 2).sum(-1))


def canonical_quat(q: torch.Tensor) -> torch.Tensor:
    """Quaternion with w >= 0 (q and −q are the same rotation)."""
    return torch.where(q[..., :1] < 0, -q, q)


class LogLoadingTask:
    """Batched task logic on torch tensors; holds the per-episode trackers of N worlds."""

    def __init__(self, num_envs: int, device: torch.device | str, config: TaskConfig = TaskConfig(),
                 spec: ForwarderSpec = DEFAULT_SPEC) -> None:
        if num_envs <= 0:
            raise TaskError(f"num_envs must be positive, got {num_envs}")
        self.cfg, self.spec, self.num_envs = config, spec, num_envs
        self.device = torch.device(device)
        f32 = dict(device=self.device, dtype=torch.float32)
        self.lower = torch.tensor(spec.active_lower, **f32)
        self.upper = torch.tensor(spec.active_upper, **f32)
        self.speed = torch.tensor(spec.action_speed, **f32)
        self.goal_lead = torch.tensor(config.goal_lead, **f32)
        self._step_size = self.speed * config.control_dt_s
        self._a7 = torch.tensor([0, 1, 2, 3, 4, 5, 5], device=self.device)
        self.p_unl = torch.tensor(spec.unloading_point_m, **f32).expand(num_envs, 3)
        self.p_tgt = torch.tensor(spec.target_point_m, **f32).expand(num_envs, 3)
        self.max_reach_m = spec.max_reach_m
        self.a_l = torch.zeros(num_envs, **f32)
        self.reached = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self.grasped = torch.zeros_like(self.reached)
        self.start_z = torch.zeros(num_envs, **f32)
        # all 9 crane joints' limits, for reset sampling (built once: a host→GPU copy per reset would synchronize)
        self._joint_lower = torch.tensor([j.lower for j in spec.joints], **f32)
        self._joint_upper = torch.tensor([j.upper for j in spec.joints], **f32)
        self._at_relief_pa = spec.hydraulic_supply.relief_pressure_pa - RELIEF_BAND_PA
        self.set_stage(config.stage)

    # ------------------------------------------------------------------ curriculum
    def set_stage(self, stage: int) -> None:
        if not 0 <= stage < self.cfg.num_stages:
            raise TaskError(f"stage {stage} out of range for {self.cfg.reward!r}")
        self.stage = stage
        terms = stage_terms(self.cfg.reward, self.cfg.reward_variant)[stage]
        self._use = {k: float(k in terms) for k in REWARD_TERMS}
        self._extra = tuple(REWARD_VARIANTS[self.cfg.reward_variant])  # the variant's terms, computed and logged

    # ------------------------------------------------------------------ actions
    def action_to_goal(self, action: torch.Tensor, goal: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Paper eq. (1): U = clip(U_prev + A·c·dt, u_min, u_max), A ∈ [-1, 1]^6 with the jaw output mirrored.

        Like the reference code, the increment is added to the previous goal (adding it to the measured q would let
        a loaded crane sag step by step); the goal is kept within ``goal_lead`` of the measured joint.
        """
        a7 = action[:, self._a7].clamp(-1.0, 1.0)  # jaw output mirrored onto both jaws
        u = torch.addcmul(goal, a7, self._step_size)
        u = torch.clamp(u, q - self.goal_lead, q + self.goal_lead)
        return torch.clamp(u, self.lower, self.upper)

    # ------------------------------------------------------------------ observation
    def observation(self, s: SimState) -> torch.Tensor:
        """The 53-value observation S = [S_fwd, S_g, S_l, S_task] (a fresh tensor)."""
        return torch.cat([
            s.q, s.qd,
            s.p_gb, canonical_quat(s.H_gb), s.v_gb, s.p_gl, s.p_gr,
            s.p_l, canonical_quat(s.H_l),
            self.p_unl, self.p_tgt, s.p_gb - s.p_l, s.p_l - self.p_unl, s.p_l - self.p_tgt, self.a_l[:, None],
        ], dim=1)

    # ------------------------------------------------------------------ reward
    def reward_terms(self, s: SimState, energy_j: torch.Tensor | None = None,
                     pressures_pa: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return self._terms(s, energy_j, pressures_pa)[0]

    @property
    def needs_energy(self) -> bool:
        """Whether the reward variant has a term computed from the pump energy (``update``'s ``energy_j``)."""
        return needs_energy(self.cfg.reward_variant)

    @property
    def needs_hydraulics(self) -> bool:
        """Whether the reward variant needs a simulator with hydraulics (pump energy or chamber pressures)."""
        return needs_hydraulics(self.cfg.reward_variant)

    @property
    def needs_pressures(self) -> bool:
        """Whether the reward variant has a term computed from the chamber pressures (``update``'s
        ``pressures_pa``)."""
        return needs_pressures(self.cfg.reward_variant)

    def _terms(self, s: SimState, energy_j: torch.Tensor | None = None, pressures_pa: torch.Tensor | None = None):
        b = self.cfg.weight_b
        # the three log distances in one batched pass: grapple point, unloading point, target
        pts = torch.stack([s.p_gb, self.p_unl, self.p_tgt], dim=1)
        x = torch.reciprocal(1.0 + (s.p_l[:, None, :] - pts).square().sum(-1))
        x_lgb, x_lunl, x_ltgt = x.unbind(1)
        terms = {
            "r1": x_lgb,
            "r2": s.p_l[:, 2] + b * x_lunl,
            "r3": b**3 * x_ltgt.square() / (s.v_l[:, 2].abs() + 1.0),
        }
        if "r4" in self._extra:
            released = self.in_bunk(s) & ~s.jaw_contact.any(dim=1)
            terms["r4"] = b**3 * x_ltgt.square() * released / (s.v_l.norm(dim=-1) + 1.0)
        if "rg" in self._extra:
            terms["rg"] = s.jaw_contact.all(dim=1).float()
        if "re" in self._extra:
            if energy_j is None:
                raise TaskError(f"reward variant {self.cfg.reward_variant!r} needs the pump energy of each control "
                                "period; this simulator reports none (use hydraulic actuators)")
            terms["re"] = -self.cfg.energy_weight_per_kj * 1e-3 * energy_j.to(x_lgb)
        if "rr" in self._extra:
            if pressures_pa is None:
                raise TaskError(f"reward variant {self.cfg.reward_variant!r} needs the chamber pressures after each "
                                "control period; this simulator reports none (use hydraulic actuators)")
            at_relief = (pressures_pa.reshape(len(pressures_pa), -1) >= self._at_relief_pa).sum(dim=1)
            terms["rr"] = -self.cfg.relief_weight * at_relief.to(x_lgb)
        return terms, x_lgb, x_ltgt

    def update(self, s: SimState, energy_j: torch.Tensor | None = None,
               pressures_pa: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Advance the episode trackers with a new state and return (reward (N,), terms). ``energy_j``: (N,) pump
        energy of the control period that led to ``s`` (J), needed by an energy-aware reward variant;
        ``pressures_pa``: (N, 2, 6) chamber pressures after it (Pa), needed by a relief-aware one."""
        terms, x_lgb, x_ltgt = self._terms(s, energy_j, pressures_pa)
        reward = self._use["r1"] * terms["r1"] + self._use["r2"] * terms["r2"] - self.cfg.step_penalty
        if self._use["r3"]:
            reward = reward + terms["r3"]
        for k in self._extra:
            if self._use[k]:
                reward = reward + terms[k]
        a_now = x_ltgt * x_lgb * distance_score(s.p_gb, self.p_tgt)
        torch.maximum(self.a_l, a_now, out=self.a_l)
        # x_lgb > 1/(1+d²) <=> distance < d: reuse the score instead of a norm
        self.reached |= x_lgb > 1.0 / (1.0 + self.cfg.reach_distance_m**2)
        self.grasped |= self.holding(s)
        return reward, terms

    def holding(self, s: SimState) -> torch.Tensor:
        """Both jaws touch the log and it is lifted off its start height."""
        return s.jaw_contact.all(dim=1) & (s.p_l[:, 2] > self.start_z + self.cfg.lift_height_m)

    # ------------------------------------------------------------------ success
    def success_paper(self, s: SimState) -> torch.Tensor:
        return distance_score(s.p_l, self.p_tgt) > self.cfg.success_x_ltgt

    def in_bunk(self, s: SimState) -> torch.Tensor:
        b = self.spec.bunk
        x, y, z = s.p_l[:, 0], s.p_l[:, 1], s.p_l[:, 2]
        return ((x > b.x_min_m) & (x < b.x_max_m) & (y.abs() < b.inner_half_width_m)
                & (z > b.floor_top_z_m) & (z < b.stake_top_z_m))

    def success_strict(self, s: SimState) -> torch.Tensor:
        """Released (no jaw contact), at rest, centre inside the bunk between the stakes."""
        at_rest = (s.v_l.norm(dim=-1) < self.cfg.rest_speed_m_s) & (s.w_l.norm(dim=-1) < self.cfg.rest_spin_rad_s)
        return self.in_bunk(s) & at_rest & ~s.jaw_contact.any(dim=1)

    def failure_reason(self, s: SimState) -> torch.Tensor:
        """Index into :data:`FAILURE_REASONS` for each world, evaluated at the end of its episode."""
        reason = torch.full((self.num_envs,), FAILURE_REASONS.index("timeout"), device=self.device, dtype=torch.long)
        out_of_reach = s.p_l[:, :2].norm(dim=-1) > self.max_reach_m
        held = self.holding(s) | (s.jaw_contact.all(dim=1) & self.grasped)
        checks = [  # reverse priority: later assignments win
            ("dropped", self.grasped & ~held & ~self.in_bunk(s)),
            ("not_released", self.in_bunk(s) & s.jaw_contact.any(dim=1)),
            ("never_grasped", self.reached & ~self.grasped),
            ("pushed_out_of_reach", ~self.grasped & out_of_reach),
            ("never_reached", ~self.reached),
            ("success", self.success_strict(s)),
        ]
        for name, mask in checks:
            reason = torch.where(mask, FAILURE_REASONS.index(name), reason)
        return reason

    def episode_log(self, s: SimState, done: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-episode statistics of the worlds in ``done`` (call before their reset)."""
        n = done.sum().clamp(min=1).float()
        reason = self.failure_reason(s)
        log = {
            "/success_rate_paper": (self.success_paper(s) & done).sum() / n,
            "/success_rate_strict": (self.success_strict(s) & done).sum() / n,
            "/a_l": (self.a_l * done).sum() / n,
        }
        for i, name in enumerate(FAILURE_REASONS):
            log[f"/outcome/{name}"] = ((reason == i) & done).sum() / n
        return log

    # ------------------------------------------------------------------ reset
    def _sample_crane(self, generator: torch.Generator, n: int, candidates: int = 16) -> torch.Tensor:
        """Crane joints uniform within their limits, rejecting poses that put the hanging grapple into the
        ground or the bunk (a real crane never starts there); passive hook joints hang straight down."""
        dev, spec = self.device, self.spec
        lower, upper = self._joint_lower, self._joint_upper
        q = lower + (upper - lower) * torch.rand((candidates, n, 9), generator=generator, device=dev)
        r, z = hook_height_m(spec, q.reshape(-1, 9))
        r, z = r.reshape(candidates, n), z.reshape(candidates, n)
        x = r * torch.cos(q[..., 0])
        y = r * torch.sin(q[..., 0])
        b, hang = spec.bunk, spec.geometry.hanging_length_m + 0.2
        over_bunk = (x > b.x_min_m - 0.6) & (x < b.x_max_m + 0.6) & (y.abs() < b.inner_half_width_m + 0.8)
        ok = (z > hang) & (~over_bunk | (z > b.stake_top_z_m + hang))
        first = torch.argmax(ok.int(), dim=0)  # first valid candidate (0 if none: keeps a sample)
        q = q[first, torch.arange(n, device=dev)]
        q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[:, 1] + q[:, 2])
        q[:, 5] = 0.0
        return q

    def reset_trackers(self, mask: torch.Tensor, log_z: torch.Tensor) -> None:
        # masked writes without boolean indexing (which would synchronize with the GPU)
        self.a_l.masked_fill_(mask, 0.0)
        self.reached.masked_fill_(mask, False)
        self.grasped.masked_fill_(mask, False)
        self.start_z.copy_(torch.where(mask, log_z, self.start_z))

    def sample_reset(self, generator: torch.Generator, log_radius_m: torch.Tensor,
                     ground_z_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Random initial (9 crane joints, log pose (7: x y z qw qx qy qz)) for all N worlds.

        The caller applies them to the worlds being reset only.
        """
        n, dev, rc = self.num_envs, self.device, self.cfg.reset

        def uni(lo, hi, size=(n,)):
            return lo + (hi - lo) * torch.rand(size, generator=generator, device=dev)

        q = self._sample_crane(generator, n)
        side = torch.where(torch.rand(n, generator=generator, device=dev) < 0.5, -1.0, 1.0)
        x = uni(*rc.along_m)
        y = side * uni(*rc.lateral_m)
        z = ground_z_m + log_radius_m + rc.drop_height_m
        yaw = uni(*rc.yaw_rad)
        pose = torch.stack([x, y, z, torch.cos(yaw / 2), torch.zeros_like(x), torch.zeros_like(x),
                            torch.sin(yaw / 2)], dim=1)
        return q, pose


def hook_height_m(spec: ForwarderSpec, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Horizontal distance from the slew axis and height of the hook joint (closed-form FK, (N, 9) joints)."""
    g = spec.geometry
    e = BOOM_ELEVATION_AT_ZERO_RAD + q[:, 1]
    phi = e + JIB_ANGLE_AT_ZERO_RAD + q[:, 2]
    tele = g.telescope_retracted_m + q[:, 3]
    r = g.pillar_offset_m + g.boom_length_m * torch.cos(e) + tele * torch.cos(phi)
    z = g.slew_height_m + g.pillar_height_m + g.boom_length_m * torch.sin(e) + tele * torch.sin(phi)
    return r, z


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score 95 % interval of a binomial proportion."""
    if n <= 0:
        return (0.0, 0.0)
    p = successes / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))
