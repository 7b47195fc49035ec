"""Scripted oracle: inverse kinematics + a state machine that loads the log through the policy's action interface.

It proves the model allows the full loading cycle. It reads only what the policy observes (joint positions,
grapple and log poses) plus the machine spec's kinematics, and outputs the 6 normalized actions.

Phases: APPROACH (hook above the log, jaws open, rotator aligned with the log axis) → DESCEND → CLOSE (closing
while lifting slightly, so the tips scoop under the log) → LIFT → CARRY (through the unloading point) → LOWER
(into the bunk) → OPEN → RETRACT.

``memoryless=True`` infers the phase from the current state alone (jaw opening, grapple–log geometry, log in the
bunk) instead of a phase register with timers: its action is then a function of the observation, which is what an
imitation learner (DAgger in :mod:`policies.pretrain`) can reproduce. The jaw angle serves as the memory that the
timers provide otherwise (a closing grapple keeps closing while it lifts a little).

CLI: ``python -m fidelity.oracle --episodes N --seed S --device cpu|cuda --json OUT.json [--memoryless]``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from fidelity.env import Randomization
from fidelity.episodes import run_episodes
from fidelity.machine import Machine, add_machine, load_machine, machine_from_args
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD, ForwarderSpec
from fidelity.task import SimState, TaskConfig
from infra import cli
from infra.host import emit_json, provenance

APPROACH, DESCEND, CLOSE, LIFT, CARRY, LOWER, OPEN, RETRACT = range(8)
PHASES = ("approach", "descend", "close", "lift", "carry", "lower", "open", "retract")


def log_axis(H_l: torch.Tensor) -> torch.Tensor:
    """Unit vector of the log axis (log-local x) in the machine frame, (N, 3), from quaternions (w, x, y, z)."""
    w, x, y, z = H_l.unbind(-1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], dim=-1)


def log_yaw(H_l: torch.Tensor) -> torch.Tensor:
    """Yaw of the log axis (log-local x) in the machine frame from its quaternion (w, x, y, z)."""
    w, x, y, z = H_l.unbind(-1)
    ax = 1 - 2 * (y * y + z * z)
    ay = 2 * (x * y + w * z)
    return torch.atan2(ay, ax)


def wrap_half_turn(a: torch.Tensor) -> torch.Tensor:
    """Wrap an angle to [0, π) (a log's axis has no direction)."""
    return torch.remainder(a, math.pi)


class CraneIK:
    """Closed-form inverse kinematics of slew, boom, jib and telescope for a hook position."""

    def __init__(self, spec: ForwarderSpec, device: torch.device, n_tele: int = 31) -> None:
        g = spec.geometry
        self.g, self.spec = g, spec
        self.tele = torch.linspace(spec.joint("j4").lower, spec.joint("j4").upper, n_tele, device=device)
        self.lo = torch.tensor([spec.joint(n).lower for n in ("j2", "j3")], device=device)
        self.hi = torch.tensor([spec.joint(n).upper for n in ("j2", "j3")], device=device)

    def solve(self, hook: torch.Tensor, j4_now: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint goals (N, 4) for j1..j4 and a feasibility flag (N,) for hook positions (N, 3)."""
        g = self.g
        j1 = torch.atan2(hook[:, 1], hook[:, 0])
        r = hook[:, :2].norm(dim=1) - g.pillar_offset_m
        zr = hook[:, 2] - g.slew_height_m - g.pillar_height_m
        dist = torch.sqrt(r * r + zr * zr).clamp(min=1e-6)[:, None]
        l1, l2 = g.boom_length_m, g.telescope_retracted_m + self.tele[None, :]
        cos_a = (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)
        reach_ok = cos_a.abs() <= 1.0
        e = torch.atan2(zr, r)[:, None] + torch.acos(cos_a.clamp(-1, 1))  # elbow up
        phi = torch.atan2(zr[:, None] - l1 * torch.sin(e), r[:, None] - l1 * torch.cos(e))
        j2 = e - BOOM_ELEVATION_AT_ZERO_RAD
        j3 = phi - e - JIB_ANGLE_AT_ZERO_RAD
        j3 = torch.remainder(j3 + math.pi, 2 * math.pi) - math.pi
        margin = 0.02
        over = (torch.relu(self.lo[0] + margin - j2) + torch.relu(j2 - self.hi[0] + margin)
                + torch.relu(self.lo[1] + margin - j3) + torch.relu(j3 - self.hi[1] + margin))
        cost = over * 100 + (~reach_ok).float() * 1e4 + 0.05 * (self.tele[None, :] - j4_now[:, None]).abs()
        k = torch.argmin(cost, dim=1)
        rows = torch.arange(hook.shape[0], device=hook.device)
        feasible = cost[rows, k] < 1.0
        q = torch.stack([j1, j2[rows, k], j3[rows, k], self.tele[k]], dim=1)
        q = torch.maximum(torch.minimum(q, torch.cat([self.hi.new_tensor([self.spec.joint("j1").upper]), self.hi,
                                                      self.hi.new_tensor([self.spec.joint("j4").upper])])),
                          torch.cat([self.lo.new_tensor([self.spec.joint("j1").lower]), self.lo,
                                     self.lo.new_tensor([self.spec.joint("j4").lower])]))
        return q, feasible


class Oracle:
    """Batched scripted controller; call :meth:`act` with the current :class:`SimState` every control step."""

    def __init__(self, num_envs: int, device: torch.device | str, spec: ForwarderSpec = DEFAULT_SPEC,
                 control_dt_s: float = TaskConfig().control_dt_s, memoryless: bool = False) -> None:
        self.spec, self.n, self.dt, self.memoryless = spec, num_envs, control_dt_s, memoryless
        self.device = torch.device(device)
        self.ik = CraneIK(spec, self.device)
        self.speed = torch.tensor(spec.action_speed, device=self.device, dtype=torch.float32)
        self.phase = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.timer = torch.zeros(num_envs, device=self.device)
        self.hold_yaw = torch.zeros(num_envs, device=self.device)
        self.grasp_xy = torch.zeros(num_envs, 2, device=self.device)
        g = spec.geometry
        self.hook_to_tcp = g.hook_to_tcp_m
        self.jaw_open = spec.joint("j8").lower + 0.05
        self.jaw_closed = spec.joint("j8").upper
        self.rot_lo, self.rot_hi = spec.joint("j7").lower, spec.joint("j7").upper
        b = spec.bunk
        self.clear_z = b.stake_top_z_m + g.hanging_length_m + 0.15  # hook height whose grapple clears the stakes
        self.safe_z = self.clear_z + 0.3  # travel height over the trailer
        self.unl = torch.tensor(spec.unloading_point_m, device=self.device, dtype=torch.float32)
        self.tgt = torch.tensor(spec.target_point_m, device=self.device, dtype=torch.float32)

    def reset(self, mask: torch.Tensor) -> None:
        self.phase[mask] = APPROACH
        self.timer[mask] = 0.0

    def _rotator_goal(self, s: SimState, yaw_target: torch.Tensor) -> torch.Tensor:
        """j7 goal so that the jaw axis (grapple x) points along ``yaw_target`` (mod π)."""
        want = wrap_half_turn(yaw_target - s.q[:, 0])  # j7 = yaw - j1, inside [0, π)
        return want.clamp(self.rot_lo + 0.01, self.rot_hi - 0.01)

    def _rotator_goal_near(self, s: SimState, yaw_target: torch.Tensor) -> torch.Tensor:
        """j7 goal for ``yaw_target`` (mod π) that is the nearer of the two equivalent solutions to the current j7.

        The carry yaw (log along the machine axis) needs j7 ≈ −j1 (mod π), which over the bunk (j1 ≈ 0) is at one of
        the rotator's end stops, 0 or π: :meth:`_rotator_goal` alone flips between them as j1 changes sign, and the
        rotator then turns half a revolution back and forth — into the log caged in the bunk while the jaws open,
        where it stalls at the relief pressure (docs/design.md, oracle)."""
        want = wrap_half_turn(yaw_target - s.q[:, 0])
        alt = torch.where(want < 0.5 * math.pi, want + math.pi, want - math.pi)
        q7 = s.q[:, 4]
        # the other solution counts only where it is (within 0.05 rad of) the rotator's range: at an end stop
        in_range = (alt > self.rot_lo - 0.05) & (alt < self.rot_hi + 0.05)
        pick = torch.where(in_range & ((alt - q7).abs() < (want - q7).abs()), alt, want)
        return pick.clamp(self.rot_lo + 0.01, self.rot_hi - 0.01)

    def jaw_fraction(self, s: SimState) -> torch.Tensor:
        """Jaw closure, 0 = open (the oracle's open goal) … 1 = fully closed."""
        return (s.q[:, 5] - self.jaw_open) / (self.jaw_closed - self.jaw_open)

    def infer_phase(self, s: SimState, rot_goal_log: torch.Tensor | None = None) -> torch.Tensor:
        """The phase a memoryless operator would pick from this state alone (see the module docstring).

        ``rot_goal_log``: the rotator goal aligned with the log (``act`` passes the one it has computed)."""
        p_l, p_gb = s.p_l, s.p_gb
        d_xy = (p_gb[:, :2] - p_l[:, :2]).norm(dim=1)
        dz = p_gb[:, 2] - p_l[:, 2]
        jaw = self.jaw_fraction(s)
        if rot_goal_log is None:
            rot_goal_log = self._rotator_goal(s, log_yaw(s.H_l))
        yaw_err = (s.q[:, 4] - rot_goal_log).abs()
        calm = s.v_gb.norm(dim=1) < 0.35
        b = self.spec.bunk
        in_bunk_xy = (p_l[:, 0] > b.x_min_m) & (p_l[:, 0] < b.x_max_m) & (p_l[:, 1].abs() < b.inner_half_width_m)
        log_rests = s.v_l.norm(dim=1) < 0.1
        # "set down": the log within 12 cm of its resting height, so that a clone that stops lowering a few cm short
        # of the oracle's goal is still told to open (docs/design.md, oracle)
        down = in_bunk_xy & ((p_l[:, 2] - self.tgt[2] < 0.12) | ((p_l[:, 2] - self.tgt[2] < 0.4) & log_rests & calm))
        # held: jaws closed around the log's axis line (a gripped log may slide along its axis, it stays held)
        rel = p_gb - p_l
        along = (rel * log_axis(s.H_l)).sum(dim=1)
        off_axis = (rel.square().sum(dim=1) - along.square()).clamp(min=0.0).sqrt()
        # a thick log stops the jaws short of 85 % closure: jaws at rest past 45 % also hold it, and so do jaws past
        # 45 % that both touch the log (while the crane lifts they creep, and the rest test alone would send the
        # oracle back to CLOSE; docs/design.md, oracle)
        jaws_stopped_on_log = (jaw > 0.45) & ((s.qd[:, 5].abs() < 0.05) | s.jaw_contact.all(dim=1))
        in_grip = (off_axis < 0.25) & (along.abs() < 1.5) & ((jaw > 0.85) | jaws_stopped_on_log)
        near_unl = (p_l[:, :2] - self.unl[:2]).norm(dim=1) < 0.25
        low_hold = p_l[:, 2] < self.safe_z - self.hook_to_tcp - 0.3
        ph = torch.full_like(self.phase, APPROACH)
        # descend when aligned over the log; once below the approach height (0.7 m above the log) keep descending
        # with looser tolerances, a state-only hysteresis: on the hydraulic machine the rotator and the hanging
        # grapple swing while the crane moves, and the strict test alone flips back to APPROACH (the stateful
        # oracle's phase register does not flip back; docs/design.md, oracle)
        aligned = (d_xy < 0.22) & (yaw_err < 0.12)
        on_the_way_down = (dz < 0.6) & (d_xy < 0.3) & (yaw_err < 0.35)
        ph = torch.where((aligned | on_the_way_down) & (jaw < 0.04), DESCEND, ph)
        # close when down at the log, or when the descent has stalled on it (the stateful oracle's 4 s timeout)
        stalled = (dz < 0.25) & (s.v_gb.norm(dim=1) < 0.03)
        # once the jaws have started to close (≥ 4 %) keep closing while the grapple lifts a little
        ph = torch.where((d_xy < 0.22) & (jaw < 0.85) & ((dz < 0.07) | stalled | ((jaw >= 0.04) & (dz < 0.25))),
                         CLOSE, ph)
        # lowering: start calm over the unloading point; once below it, a swinging log still counts as lowering
        lowering = (near_unl & calm) | (in_bunk_xy & ((p_l[:, :2] - self.unl[:2]).norm(dim=1) < 0.8)
                                        & (p_l[:, 2] < self.unl[2] - 0.1))
        ph = torch.where(in_grip, torch.where(lowering, LOWER, torch.where(low_hold & ~near_unl, LIFT, CARRY)), ph)
        ph = torch.where(down & (jaw >= 0.15) & (off_axis < 0.4) & (along.abs() < 1.5), OPEN, ph)
        ph = torch.where(in_bunk_xy & (p_l[:, 2] - self.tgt[2] < 0.4) & (jaw < 0.15), RETRACT, ph)
        return ph

    def act(self, s: SimState) -> torch.Tensor:
        """The 6 normalized actions for state ``s`` (advances the phase register unless memoryless)."""
        self.timer += self.dt
        d_xy = (s.p_gb[:, :2] - s.p_l[:, :2]).norm(dim=1)
        rot_goal_log = self._rotator_goal(s, log_yaw(s.H_l))
        if self.memoryless:
            self.phase = self.infer_phase(s, rot_goal_log)
        else:
            self._transitions(s, d_xy, rot_goal_log)
        return self._targets(s, d_xy, rot_goal_log)

    def _transitions(self, s: SimState, d_xy: torch.Tensor, rot_goal_log: torch.Tensor) -> None:
        """Phase register update of the (default) stateful oracle."""
        ph, p_l, p_gb = self.phase, s.p_l, s.p_gb
        yaw_err = (s.q[:, 4] - rot_goal_log).abs()
        calm = s.v_gb.norm(dim=1) < 0.35
        go = (ph == APPROACH) & (d_xy < 0.18) & (yaw_err < 0.08) & calm & (self.timer > 1.0)
        self._switch(go, DESCEND)
        go = (ph == DESCEND) & ((p_gb[:, 2] - p_l[:, 2] < 0.07) | (self.timer > 4.0))
        self._switch(go, CLOSE)
        go = (ph == CLOSE) & (((s.q[:, 5] > self.jaw_closed - 0.08) & (self.timer > 1.0)) | (self.timer > 3.0))
        self._switch(go, LIFT)
        go = (ph == LIFT) & (p_l[:, 2] > self.safe_z - self.hook_to_tcp - 0.3)
        self._switch(go, CARRY)
        # failed grasp (log not in the grapple): open and try again
        lost = (ph >= LIFT) & (ph <= CARRY) & ((p_l - p_gb).norm(dim=1) > 0.45) & (self.timer > 0.5)
        self._switch(lost, APPROACH)
        near_unl = (p_l[:, :2] - self.unl[:2]).norm(dim=1) < 0.25
        go = (ph == CARRY) & near_unl & calm
        self._switch(go, LOWER)
        go = (ph == LOWER) & ((p_l[:, 2] - self.tgt[2] < 0.08) | (self.timer > 6.0))
        self._switch(go, OPEN)
        go = (ph == OPEN) & (self.timer > 1.5)
        self._switch(go, RETRACT)

    def _targets(self, s: SimState, d_xy: torch.Tensor, rot_goal_log: torch.Tensor) -> torch.Tensor:
        """Joint-goal tracking actions for the current phases."""
        n, dev, ph, p_l, p_gb = self.n, self.device, self.phase, s.p_l, s.p_gb
        # ------------------------------------------------------------ hook targets per phase
        up = torch.tensor([0.0, 0.0, 1.0], device=dev)
        hook = torch.zeros(n, 3, device=dev)
        over_log = torch.cat([p_l[:, :2], torch.zeros(n, 1, device=dev)], dim=1)
        above_log = over_log + up * (p_l[:, 2:3] + self.hook_to_tcp + 0.7)
        descend = over_log + up * (p_l[:, 2:3] + self.hook_to_tcp + 0.03)
        # a real operator lifts before slewing: far from the log and low, first go straight up to the safe height
        hook_now = p_gb + up * self.hook_to_tcp
        b = self.spec.bunk
        over_trailer = ((hook_now[:, 0] > b.x_min_m - 1.0) & (hook_now[:, 0] < b.x_max_m + 1.0)
                        & (hook_now[:, 1].abs() < b.inner_half_width_m + 1.2))
        low = over_trailer & (hook_now[:, 2] < self.clear_z - 0.15) & (d_xy > 1.0)
        safe = torch.full((n, 1), self.safe_z, device=dev)
        lift_first = torch.cat([hook_now[:, :2], safe], dim=1)
        keep_high = torch.cat([p_l[:, :2], safe], dim=1)
        approach = torch.where(low[:, None], lift_first, torch.where(over_trailer[:, None], keep_high, above_log))
        hook = torch.where((ph == APPROACH)[:, None], approach, hook)
        hook = torch.where((ph == DESCEND)[:, None], descend, hook)
        if self.memoryless:  # the jaw closure stands in for the time spent closing
            close_lift = torch.clamp((self.jaw_fraction(s) - 0.3) / 0.6, 0.0, 1.0)[:, None] * 0.10
        else:
            close_lift = torch.clamp(self.timer - 0.4, 0.0, 1.0)[:, None] * 0.10
        hook = torch.where((ph == CLOSE)[:, None], descend + up * close_lift, hook)
        lift = over_log + up * self.safe_z
        hook = torch.where((ph == LIFT)[:, None], lift, hook)
        unl_hook = torch.cat([self.unl[:2].expand(n, 2), torch.full((n, 1), self.safe_z, device=dev)], dim=1)
        hook = torch.where((ph == CARRY)[:, None], unl_hook, hook)
        lower = torch.cat([self.unl[:2].expand(n, 2), (self.tgt[2] + self.hook_to_tcp + 0.02).expand(n, 1)], dim=1)
        hook = torch.where((ph == LOWER)[:, None], lower, hook)
        hook = torch.where((ph == OPEN)[:, None], lower, hook)
        hook = torch.where((ph == RETRACT)[:, None], unl_hook, hook)
        q_arm, _ = self.ik.solve(hook, s.q[:, 3])
        # ------------------------------------------------------------ rotator and jaws
        carry_yaw = torch.zeros(n, device=dev)  # log along the machine axis in the bunk
        rot = torch.where(ph <= CLOSE, rot_goal_log, self._rotator_goal_near(s, carry_yaw))
        # lifting, and opening around the log in the bunk (stakes and floor hold it): the rotator holds still
        rot = torch.where((ph == LIFT) | (ph == OPEN), s.q[:, 4], rot)
        jaw = torch.where((ph >= CLOSE) & (ph <= LOWER), torch.full((n,), self.jaw_closed + 0.3, device=dev),
                          torch.full((n,), self.jaw_open, device=dev))
        q_des = torch.cat([q_arm, rot[:, None], jaw[:, None]], dim=1)
        q_cur = torch.cat([s.q[:, :5], s.q[:, 5:6]], dim=1)
        gain = torch.tensor([1.6, 1.6, 1.6, 1.6, 2.0, 4.0], device=dev)
        speed6 = self.speed[:6]
        a = (gain * (q_des - q_cur) / speed6).clamp(-1.0, 1.0)
        return a

    def _switch(self, mask: torch.Tensor, phase: int) -> None:
        self.phase = torch.where(mask, torch.full_like(self.phase, phase), self.phase)
        self.timer = torch.where(mask, torch.zeros_like(self.timer), self.timer)


@dataclass
class OracleActor:
    """The oracle as an actor of :func:`fidelity.episodes.run_episodes`: it acts on the state of ``env``'s simulator
    (not on the observation), and its ``reset`` restarts the phase register of the worlds whose episode ends."""

    oracle: Oracle
    env: object  #: the :class:`fidelity.env.LogLoadingEnv` the oracle drives

    def __call__(self, obs) -> torch.Tensor:
        return self.oracle.act(self.env.sim.state())

    def reset(self, mask: torch.Tensor) -> None:
        self.oracle.reset(mask)


def run_oracle(episodes: int, seed: int = 0, device: str = "cpu", num_envs: int | None = None,
               backend: str = "mjwarp", progress: bool = True, memoryless: bool = False,
               log_radius_scale: float = 1.0, machine: Machine | None = None) -> dict:
    """Run the oracle for ``episodes`` randomized episodes (log radius × ``log_radius_scale``) through
    :func:`fidelity.episodes.run_episodes`; return the settings and the result schema
    (:meth:`fidelity.episodes.EpisodeResult.to_dict`). The episodes are the env's own draws from ``seed``: a batch
    starts from the worlds the last one's timeouts reset (``reuse_fresh_worlds``). ``machine``: the crane, bunk and
    log start region (default: the shipped paper forwarder)."""
    # here, not at the top: importing mujoco_warp costs seconds, and the Exudyn side imports Oracle without it
    from fidelity.lowfi.env import make_env

    if log_radius_scale <= 0:
        raise ValueError(f"log_radius_scale must be positive, got {log_radius_scale}")
    machine = machine or load_machine()
    num_envs = min(episodes, num_envs or (64 if device == "cpu" else 1024))
    rand = Randomization(log_radius_scale=(log_radius_scale, log_radius_scale))
    env = make_env(num_envs, device=device, backend=backend, seed=seed, randomization=rand, spec=machine.spec,
                   task_config=machine.task_config())
    oracle = Oracle(num_envs, env.device, env.spec, env.cfg.control_dt_s, memoryless=memoryless)

    def report(score) -> None:
        print(f"oracle: {score.episodes}/{episodes} episodes, strict {score.strict / score.episodes:.3f}, "
              f"paper {score.paper / score.episodes:.3f}", file=sys.stderr)

    result = run_episodes(env, OracleActor(oracle, env), episodes, reuse_fresh_worlds=True,
                          progress=report if progress else None)
    return {"seed": seed, "device": str(env.device), **provenance(str(env.device)), "forwarder": machine.record(),
            "backend": backend,
            "memoryless": memoryless, "log_radius_scale": log_radius_scale, **result.to_dict()}


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python -m fidelity.oracle",
                                description="Run the scripted IK oracle on the mujoco-warp environment.")
    parser.add_argument("--episodes", type=cli.positive_int, default=256)
    parser.add_argument("--seed", type=cli.nonnegative_int, default=0)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--num-envs", type=cli.positive_int, default=None,
                        help="worlds run in parallel (default: 64 on the CPU, 1024 on the GPU)")
    parser.add_argument("--backend", default="mjwarp", choices=["mjwarp", "mjc"])
    parser.add_argument("--json", type=Path, default=None, help="write the result JSON here")
    parser.add_argument("--memoryless", action="store_true", help="phase inferred from the state (DAgger expert)")
    parser.add_argument("--log-radius-scale", type=cli.float_in(0.2, 3.0), default=1.0,
                        help="log radius × this (generalization rows)")
    add_machine(parser)
    cli.add_verbose(parser)
    args = parser.parse_args(argv)
    machine = machine_from_args(args)
    with cli.refusing():  # before the environment is built
        if args.backend == "mjc" and args.device != "cpu":
            raise cli.CliError("--backend mjc runs on the CPU only (--device cpu)")
        cli.refuse_missing_cuda(args.device)
        if args.json:
            cli.refuse_unwritable_file(args.json, "--json")
    result = run_oracle(args.episodes, args.seed, args.device, args.num_envs, args.backend,
                        memoryless=args.memoryless, log_radius_scale=args.log_radius_scale, machine=machine)

    emit_json(result, args.json)


if __name__ == "__main__":
    main()
