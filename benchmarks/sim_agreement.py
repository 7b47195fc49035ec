"""Cross-simulator agreement: the batched hydraulic mujoco-warp env and the Exudyn hydraulic model, machine as shipped.

    python benchmarks/sim_agreement.py [--duration-s 5.04] [--oracle-episodes 16] [--seed 0] [--workers 2]
        [--exudyn-fine-step-ms 1] [--mjwarp-fine-case 12:20:0.125] [--json out/sim_agreement.json]

Both simulators run the same machine (``fidelity.spec``: joint armature on, every contact of each simulator on, the
shipped hydraulic settings: :class:`fidelity.lowfi.hydraulics.crane.HydraulicDriveConfig` and
:func:`fidelity.exudyn.env.make_sim_config`) from the same start states on the CPU:

* **Scripted cases** (``--duration-s`` each, two worlds per start): ``beside`` — the crane plane beside the trailer,
  grapple in the air, nothing in reach but the cylinders' and motors' end stops; ``over`` — the grapple hanging
  between the bunk's stakes with the jaw tips below the stake tops, slewing towards a stake. Scripts: ``valve`` —
  valve commands set directly in both (the servo layer bypassed: a few functions part open, all six full open so that
  the pump's flow sharing saturates, all reversed, all closed so that the oil columns ring, sines of different
  frequency per function; over the bunk: the slew towards the stake and back, the grapple closing and opening);
  ``goals`` — joint goals ramped at the spec's action speeds through each simulator's servo layer (out, back, hold;
  over the bunk: the slew only). Metrics: per active joint the RMS over time of the joint difference relative to the
  joint's travel in the Exudyn run (its range over the run, at least :data:`TRAVEL_FLOOR`), worst world; the pump
  energy difference relative to Exudyn's, worst world; RMS chamber-pressure difference relative to Exudyn's RMS gauge
  pressure (reported, not checked: it includes the phase of the ringing); relief arrivals
  (:data:`fidelity.episodes.RELIEF_BAND_PA`) per function.
* **Oracle** in closed loop (:class:`fidelity.oracle.Oracle`, ``--oracle-episodes`` worlds of the task's seeded
  episodes through :func:`fidelity.episodes.run_episodes`): the share of (world, control step) whose oracle phase is
  the same in both, success, pump energy per episode, relief arrivals, grapple-path RMSE.

Checks (``checks`` in the JSON, each with value, threshold and pass): every scripted case's worst joint
≤ :data:`JOINT_RMS_OF_TRAVEL_MAX` of travel and pump energy ≤ :data:`PUMP_ENERGY_MAX`; oracle phase agreement
≥ :data:`PHASE_AGREEMENT_MIN`.

Physics only one simulator has is measured separately (``one_sided``): the crane–stake contact of mujoco-warp (the
control periods at whose end a crane geom touches a stake; over the bunk the same metrics for mujoco-warp with the
stakes touching the log only, ``mjcf.SimOptions.crane_stake_contact=False``, against Exudyn and against itself with
them); the Exudyn step error
(the scripted cases once more at ``--exudyn-fine-step-ms``, the same metrics between the two Exudyn runs) and the
mujoco-warp step error (once more with ``--mjwarp-fine-case`` sub-stepping, against the shipped run and against
Exudyn), which bound how much of a difference each simulator's step explains.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from fidelity.episodes import RELIEF_BAND_PA, run_episodes
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.exudyn.sim import ExudynVecSim
from fidelity.lowfi import mjcf
from fidelity.lowfi.env import make_env as make_lowfi
from fidelity.lowfi.hydraulics.crane import HydraulicDriveConfig
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.oracle import PHASES, CraneIK, Oracle, OracleActor
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.task import TaskConfig
from infra import cli
from infra.files import atomic_write_json
from infra.host import provenance
from transfer.evaluation import path_rmse

ROOT = Path(__file__).resolve().parents[1]
#: the active joints (state ``q`` order) and the hydraulic functions (valve / pressure column order)
JOINTS = ("j1", "j2", "j3", "j4", "j7", "j8", "j9")
FUNCTIONS = ("slew", "boom_lift", "jib_tilt", "telescope", "rotator", "grapple")
#: the smallest travel a joint difference is divided by (rad for the hinges, m for the telescope j4)
TRAVEL_FLOOR = 0.05
JOINT_RMS_OF_TRAVEL_MAX = 0.02
PUMP_ENERGY_MAX = 0.02
PHASE_AGREEMENT_MIN = 0.95
TANK_PA = 1.0e5
#: log pose of the scripted cases (x, y, z, quaternion w, x, y, z): on the ground, out of the crane's way
LOG_POSE = (3.0, -4.0, DEFAULT_SPEC.log.radius_m, 1.0, 0.0, 0.0, 0.0)
#: hook positions aimed at by the scripted starts (machine frame, m; the grapple hangs ``hook_to_tcp_m`` below),
#: rotator angle (rad), slew direction (±1). Over the bunk the jaw tips start 0.5–0.7 m below the stake tops.
STARTS = {
    "beside": (((2.5, 3.5, 4.0), 1.0, 1.0), ((1.5, 4.0, 3.2), 0.5, -1.0)),
    "over": (((3.1, 0.45, 3.1), 1.5708, 1.0), ((5.0, -0.5, 3.1), 1.5708, -1.0)),
}
JAW_START_RAD = -0.3  # jaws part open


def start_poses(start: str, spec=DEFAULT_SPEC) -> tuple[np.ndarray, np.ndarray]:
    """(worlds, 9) crane joints of a start (slew, boom, jib, telescope from the oracle's closed-form IK for the
    hook position, within the joint limits: the nearest reachable where it is out of reach; the hook hanging
    straight, rotator and jaws as given) and (worlds,) slew directions."""
    hook = torch.tensor([p for p, _, _ in STARTS[start]], dtype=torch.float32)
    j, _ = CraneIK(spec, torch.device("cpu")).solve(hook, torch.full((len(hook),), 0.5))
    q = np.zeros((len(hook), 9))
    q[:, :4] = j.double().numpy()
    q[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[:, 1] + q[:, 2])
    q[:, 6] = [r for _, r, _ in STARTS[start]]
    q[:, 7:9] = JAW_START_RAD
    return q, np.array([s for _, _, s in STARTS[start]])


def valve_script(start: str, t_s: float, slew_sign: np.ndarray) -> np.ndarray:
    """(worlds, 6) valve commands in [−1, 1] at time ``t_s`` (FUNCTIONS order; the slew's sign per world)."""
    u = np.zeros(6)
    if start == "beside":
        if t_s < 0.8:
            u[[1, 3, 5]] = (0.6, 0.8, -0.5)
        elif t_s < 1.4:
            u[:] = 1.0
        elif t_s < 2.0:
            u[:] = -0.7
        elif 2.6 <= t_s < 4.2:
            u[:] = 0.8 * np.sin(2 * np.pi * np.array([1.0, 1.5, 2.0, 2.5, 1.2, 3.0]) * (t_s - 2.6))
    else:
        if t_s < 2.5:
            u[0] = 0.6
        elif t_s < 4.0:
            u[0] = -0.6
        if t_s < 0.6:
            u[5] = 0.5
        elif 3.0 <= t_s < 3.6:
            u[5] = -0.5
    out = np.tile(u, (len(slew_sign), 1))
    out[:, 0] *= slew_sign
    return out


def goal_rate(start: str, t_s: float, slew_sign: np.ndarray) -> np.ndarray:
    """(worlds, 7) joint-goal rates as shares of the spec's action speeds at time ``t_s`` (JOINTS order)."""
    if start == "beside":  # the slew away from the trailer (into its end stop), not towards the stakes
        r = np.array([1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
        return np.tile(r if t_s < 1.5 else -r if t_s < 3.0 else 0.0 * r, (len(slew_sign), 1))
    r = np.zeros(7)
    r[0] = 1.0 if t_s < 2.5 else -1.0 if t_s < 4.0 else 0.0
    out = np.tile(r, (len(slew_sign), 1))
    out[:, 0] *= slew_sign
    return out


def _joint_limits(spec=DEFAULT_SPEC) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([spec.joint(j).lower for j in JOINTS]), np.array([spec.joint(j).upper for j in JOINTS]))


class _MjWarpRun:
    """The scripted case in the batched hydraulic mujoco-warp env (its shipped settings)."""

    def __init__(self, n: int, crane_stake_contact: bool = True, drive: HydraulicDriveConfig | None = None) -> None:
        self.sim = MjWarpSim(n, "cpu", actuators="hydraulic", hydraulic=drive or HydraulicDriveConfig(),
                             options=mjcf.SimOptions(crane_stake_contact=crane_stake_contact))
        names = [self.sim.mj_model.geom(i).name for i in range(self.sim.mj_model.ngeom)]
        self.stakes = torch.tensor([i for i, g in enumerate(names) if g.startswith("stake")])
        ix = self.sim.index
        self.not_crane = torch.tensor(sorted({ix.log_geom, ix.ground_geom, *self.stakes.tolist(),
                                              *[i for i, g in enumerate(names) if g.startswith("bunk")]}))

    def reset(self, q: np.ndarray) -> None:
        n = len(q)
        self.sim.reset(torch.ones(n, dtype=torch.bool), torch.tensor(q, dtype=torch.float32),
                       torch.tensor([LOG_POSE] * n, dtype=torch.float32))

    def q(self) -> np.ndarray:
        return self.sim.state().q.double().numpy()

    def step(self, goal: np.ndarray, valve: np.ndarray | None) -> None:
        """One control period: ``valve`` (worlds, 6) the valve commands, None: the servo layer's (NaN override)."""
        self.sim.hydraulics.valve_override.assign(np.full((self.sim.num_worlds, 6), np.nan) if valve is None
                                                  else valve)
        self.sim.set_goals(torch.tensor(goal, dtype=torch.float32))
        self.sim.step()

    def readings(self) -> tuple[np.ndarray, np.ndarray]:
        return self.sim.pressures().double().numpy(), self.sim.energy().double().numpy()

    def stake_contact(self) -> np.ndarray:
        """(worlds,) bool: a crane geom (not the log, ground or bunk) touches a stake after the last step."""
        s = self.sim
        na = int(s._nacon[0])
        geom, world, dist = s._con_geom[:na], s._con_world[:na], s._con_dist[:na]
        stake = torch.isin(geom, self.stakes)
        crane = ~torch.isin(geom, self.not_crane)
        hit = (dist < 0.005) & ((stake[:, 0] & crane[:, 1]) | (stake[:, 1] & crane[:, 0]))
        out = torch.zeros(s.num_worlds, dtype=torch.bool)
        out[world[hit].long()] = True
        return out.numpy()


class _ExudynRun:
    """The scripted case on Exudyn worlds in this process (hydraulic back-end, contact on)."""

    def __init__(self, n: int, step_s: float | None) -> None:
        cfg = make_sim_config("hydraulic") if step_s is None else make_sim_config("hydraulic", step_s=step_s)
        self.sim = ExudynVecSim(n, DEFAULT_SPEC, cfg, workers=0, control_dt_s=TaskConfig().control_dt_s)

    def reset(self, q: np.ndarray) -> None:
        n = len(q)
        self.sim.reset(torch.ones(n, dtype=torch.bool), torch.tensor(q), torch.tensor([LOG_POSE] * n))

    def q(self) -> np.ndarray:
        return self.sim.state().q.double().numpy()

    def step(self, goal: np.ndarray, valve: np.ndarray | None) -> None:
        for i, w in enumerate(self.sim.local):
            w.act.valve_override = None if valve is None else valve[i].copy()
        self.sim.set_goals(torch.tensor(goal))
        self.sim.step()
        if self.sim.bad_worlds().any():
            raise RuntimeError(f"Exudyn solver failure: {self.sim.failure_reasons}")

    def readings(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.sim.pressures(), dtype=float), np.asarray(self.sim.energy(), dtype=float)

    def close(self) -> None:
        self.sim.close()


def play(run, start: str, script: str, duration_s: float) -> dict:
    """One scripted case on ``run``: joints (steps + 1, worlds, 7) from the start, pressures (steps, worlds, 2, 6)
    and stake contacts (steps, worlds) after each control period, pump energy per world (J)."""
    q0, sign = start_poses(start)
    run.reset(q0)
    s0 = run.sim.state()  # views of simulator memory: copied at once
    start_grapple = s0.p_gb.double().numpy().copy()
    tips_z = torch.minimum(s0.p_gl[:, 2], s0.p_gr[:, 2]).double().numpy().copy()
    dt = TaskConfig().control_dt_s
    speed = np.asarray(DEFAULT_SPEC.action_speed, dtype=float)
    lo, hi = _joint_limits()
    goal = run.q()
    joints, pressures, contact = [run.q()], [], []
    energy = np.zeros(len(q0))
    t0 = time.perf_counter()
    for k in range(round(duration_s / dt)):
        t = k * dt
        if script == "valve":
            valve, goal = valve_script(start, t, sign), run.q()
        else:
            valve, goal = None, np.clip(goal + goal_rate(start, t, sign) * speed * dt, lo, hi)
        run.step(goal, valve)
        joints.append(run.q())
        p, e = run.readings()
        pressures.append(p)
        energy += e
        if hasattr(run, "stake_contact"):
            contact.append(run.stake_contact())
    return {"joints": np.array(joints), "pressures": np.array(pressures), "energy_j": energy,
            "stake_contact": np.array(contact) if contact else None, "wall_s": time.perf_counter() - t0,
            "start_grapple_m": np.round(start_grapple, 3).tolist(), "start_jaw_tip_z_m": np.round(tips_z, 3).tolist()}


def relief_arrivals(pressures: np.ndarray, relief_pa: float) -> dict[str, int]:
    """Arrivals of a chamber at relief per function (as :class:`fidelity.episodes.EpisodeScorer` counts them) in
    pressures (steps, worlds, 2, 6), all worlds together."""
    at = pressures >= relief_pa - RELIEF_BAND_PA
    arrived = at.copy()
    arrived[1:] &= ~at[:-1]
    return {fn: int(n) for fn, n in zip(FUNCTIONS, arrived.sum(axis=(0, 1, 2)))}


def differences(a: dict, b: dict) -> dict:
    """Joint, energy and pressure differences of run ``a`` against run ``b`` (the reference): per joint the worst
    world's RMS difference over time relative to the joint's travel in ``b``; the worst world's pump-energy
    difference relative to ``b``'s; per function the worst world's RMS chamber-pressure difference relative to
    ``b``'s RMS gauge pressure (both chambers)."""
    qa, qb = a["joints"], b["joints"]
    travel = np.maximum(np.ptp(qb, axis=0), TRAVEL_FLOOR)  # (worlds, 7)
    rms = np.sqrt(((qa - qb) ** 2).mean(axis=0)) / travel
    pa, pb = a["pressures"], b["pressures"]
    gauge = np.sqrt(((pb - TANK_PA) ** 2).mean(axis=(0, 2)))  # (worlds, 6)
    prms = np.sqrt(((pa - pb) ** 2).mean(axis=(0, 2))) / np.maximum(gauge, 1e5)
    e = np.abs(a["energy_j"] - b["energy_j"]) / np.maximum(np.abs(b["energy_j"]), 1.0)
    return {"joint_rms_of_travel": {j: float(rms[:, i].max()) for i, j in enumerate(JOINTS)},
            "joint_rms_of_travel_max": float(rms.max()),
            "joint_travel": {j: np.round(travel[:, i], 4).tolist() for i, j in enumerate(JOINTS)},
            "final_joints_a": np.round(qa[-1], 4).tolist(), "final_joints_b": np.round(qb[-1], 4).tolist(),
            "pressure_rms_of_gauge": {fn: float(prms[:, i].max()) for i, fn in enumerate(FUNCTIONS)},
            "pump_energy_a_j": np.round(a["energy_j"], 1).tolist(), "pump_energy_b_j": np.round(b["energy_j"], 1)
            .tolist(), "pump_energy_difference": float(e.max())}


def check(value: float, threshold: float, at_most: bool) -> dict:
    return {"value": value, "threshold": threshold, "pass": bool(value <= threshold if at_most else
                                                                  value >= threshold)}


def drive_case(text: str) -> HydraulicDriveConfig | None:
    """``MECH:CIRCUIT:SUB_MS`` (as ``benchmarks/hydraulic_env_convergence.py``) → the shipped drive settings with
    that MuJoCo, circuit and pressure sub-stepping; ``none`` → None."""
    if text == "none":
        return None
    try:
        mech, circ, sub = text.split(":")
        return replace(HydraulicDriveConfig(), mechanics_substeps=int(mech), circuit_substeps=int(circ),
                       hydraulic_substep_s=float(sub) * 1e-3)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected MECH:CIRCUIT:SUB_MS (e.g. 12:20:0.125) or none, got {text!r}"
                                         + (f" ({exc})" if "must" in str(exc) else "")) from None


def scripted(duration_s: float, fine_step_s: float | None, fine_drive: HydraulicDriveConfig | None = None) -> dict:
    """Every scripted case (start × script) in both simulators (and Exudyn at the fine step, mujoco-warp at the
    fine drive settings)."""
    relief = float(DEFAULT_SPEC.hydraulic_supply.relief_pressure_pa)
    cases = {}
    for start in STARTS:
        n = len(STARTS[start])
        mj = _MjWarpRun(n)
        mj_free = _MjWarpRun(n, crane_stake_contact=False) if start == "over" else None
        mj_fine = _MjWarpRun(n, drive=fine_drive) if fine_drive is not None else None
        ex = _ExudynRun(n, None)
        fine = _ExudynRun(n, fine_step_s) if fine_step_s is not None else None
        try:
            for script in ("valve", "goals"):
                name = f"{start}_{script}"
                a, b = play(mj, start, script, duration_s), play(ex, start, script, duration_s)
                d = differences(a, b)
                contact = a["stake_contact"]
                row = {"start": start, "script": script, "worlds": n, "steps": len(a["pressures"]), **d,
                       "relief_arrivals": {"mjwarp_hydraulic": relief_arrivals(a["pressures"], relief),
                                           "exudyn_hydraulic": relief_arrivals(b["pressures"], relief)},
                       "wall_s": {"mjwarp_hydraulic": round(a["wall_s"], 2), "exudyn_hydraulic": round(b["wall_s"], 2)},
                       "start_grapple_m": {"mjwarp_hydraulic": a["start_grapple_m"],
                                           "exudyn_hydraulic": b["start_grapple_m"]},
                       "start_jaw_tip_z_m": {"mjwarp_hydraulic": a["start_jaw_tip_z_m"],
                                             "exudyn_hydraulic": b["start_jaw_tip_z_m"]},
                       "mjwarp_stake_contact_steps": contact.sum(axis=0).tolist()}
                # the first control period at whose end a crane geom touches a stake (a touch that ends within a
                # period is not seen: the contact list is the last MuJoCo step's)
                row["mjwarp_first_stake_contact_step"] = [int(np.argmax(c)) + 1 if c.any() else None
                                                          for c in contact.T]
                if mj_free is not None:
                    a0 = play(mj_free, start, script, duration_s)
                    row["without_mjwarp_stake_contact"] = {
                        "mjwarp_vs_exudyn": differences(a0, b), "stake_contact_effect_in_mjwarp": differences(a, a0),
                        "mjwarp_stake_contact_steps": a0["stake_contact"].sum(axis=0).tolist()}
                if fine is not None:
                    c = play(fine, start, script, duration_s)
                    row["exudyn_step_error"] = {"step_s": [ex.sim.cfg.model.step_s, fine_step_s],
                                                **differences(b, c)}
                if mj_fine is not None:
                    f = play(mj_fine, start, script, duration_s)
                    row["mjwarp_step_error"] = differences(a, f)
                    row["mjwarp_fine_vs_exudyn"] = differences(f, b)
                row["checks"] = {"joints": check(d["joint_rms_of_travel_max"], JOINT_RMS_OF_TRAVEL_MAX, True),
                                 "pump_energy": check(d["pump_energy_difference"], PUMP_ENERGY_MAX, True)}
                cases[name] = row
                print(f"{name}: joints {100 * d['joint_rms_of_travel_max']:.2f} % of travel (worst "
                      f"{max(d['joint_rms_of_travel'], key=d['joint_rms_of_travel'].get)}), pump energy "
                      f"{100 * d['pump_energy_difference']:.2f} %, mjwarp stake contact steps "
                      f"{row['mjwarp_stake_contact_steps']}", file=sys.stderr, flush=True)
        finally:
            ex.close()
            if fine is not None:
                fine.close()
    return cases


class _Recorder:
    """Wraps the oracle actor: keeps the oracle's phase and the simulator's active joints at every step."""

    def __init__(self, oracle: Oracle, env) -> None:
        self.actor, self.oracle, self.env = OracleActor(oracle, env), oracle, env
        self.phases: list[np.ndarray] = []
        self.joints: list[np.ndarray] = []

    def __call__(self, obs) -> torch.Tensor:
        self.joints.append(self.env.sim.state().q.detach().cpu().double().numpy().copy())
        a = self.actor(obs)
        self.phases.append(self.oracle.phase.detach().cpu().numpy().copy())
        return a

    def reset(self, mask: torch.Tensor) -> None:
        self.actor.reset(mask)


def _phase_agreement(a: dict, b: dict) -> dict:
    """Phase agreement of two oracle runs: overall, per world, and the first step of each world where they differ."""
    same = a["phases"] == b["phases"]  # (steps, worlds)
    return {"phase_agreement": float(same.mean()),
            "phase_agreement_per_world": np.round(same.mean(axis=0), 4).tolist(),
            "first_phase_difference_step": [int(np.argmin(c)) if not c.all() else None for c in same.T]}


def oracle_closed_loop(episodes: int, seed: int, workers: int, fine_drive: HydraulicDriveConfig | None = None) -> dict:
    """The oracle on ``episodes`` worlds of the seeded task in both simulators (one batch each; with ``fine_drive``
    also in mujoco-warp at that sub-stepping, reported as ``mjwarp_step_error`` and ``mjwarp_fine_vs_exudyn``)."""
    task = TaskConfig()
    envs = {"mjwarp_hydraulic": lambda: make_lowfi(episodes, device="cpu", task_config=task, seed=seed,
                                                   actuators="hydraulic"),
            "exudyn_hydraulic": lambda: ExudynVecEnv(episodes, make_sim_config("hydraulic"),
                                                     workers=min(workers, episodes), task_config=task, seed=seed)}
    if fine_drive is not None:
        envs["mjwarp_hydraulic_fine"] = lambda: make_lowfi(episodes, device="cpu", task_config=task, seed=seed,
                                                           actuators="hydraulic", hydraulic=fine_drive)
    runs = {}
    for name, make in envs.items():
        env = make()
        try:
            rec = _Recorder(Oracle(episodes, env.device, env.spec, env.cfg.control_dt_s), env)
            res = run_episodes(env, rec, episodes, traces=True)
        finally:
            if hasattr(env, "close"):
                env.close()
        runs[name] = {"result": res, "phases": np.array(rec.phases), "joints": np.array(rec.joints)}
        print(f"oracle {name}: paper {res.success_rate_paper:.3f}, {res.wall_time_s:.0f} s", file=sys.stderr,
              flush=True)
    a, b = runs["mjwarp_hydraulic"], runs["exudyn_hydraulic"]
    ea, eb = np.array(a["result"].episode_energy_j), np.array(b["result"].episode_energy_j)
    qa, qb = a["joints"], b["joints"]
    travel = np.maximum(np.ptp(qb, axis=0), TRAVEL_FLOOR)
    rms = np.sqrt(((qa - qb) ** 2).mean(axis=0)) / travel
    out = {
        "episodes": episodes, "seed": seed, "steps": int(qa.shape[0]), **_phase_agreement(a, b),
        "phase_steps": {sim: {ph: int((r["phases"] == i).sum()) for i, ph in enumerate(PHASES)}
                        for sim, r in runs.items()},
        "success_paper": {sim: r["result"].success_rate_paper for sim, r in runs.items()},
        "success_strict": {sim: r["result"].success_rate_strict for sim, r in runs.items()},
        "pump_energy_j": {sim: np.round(r["result"].episode_energy_j, 1).tolist() for sim, r in runs.items()},
        "pump_energy_difference_per_world": np.round(np.abs(ea - eb) / np.maximum(np.abs(eb), 1.0), 4).tolist(),
        "joint_rms_of_travel": {j: float(rms[:, i].max()) for i, j in enumerate(JOINTS)},
        "grapple_path_rmse_m": path_rmse(a["result"].traces["p_gb"], b["result"].traces["p_gb"]),
        "peak_pressure_max_pa": {sim: float(r["result"].peak_pressure_pa.max()) for sim, r in runs.items()},
        "relief": {sim: r["result"].relief_dict() for sim, r in runs.items()},
        "wall_s": {sim: round(r["result"].wall_time_s, 1) for sim, r in runs.items()},
    }
    if fine_drive is not None:
        f = runs["mjwarp_hydraulic_fine"]
        ef = np.array(f["result"].episode_energy_j)
        for key, (x, ex) in (("mjwarp_step_error", (a, ea)), ("mjwarp_fine_vs_exudyn", (b, eb))):
            out[key] = {**_phase_agreement(f, x), "grapple_path_rmse_m": path_rmse(f["result"].traces["p_gb"],
                                                                                   x["result"].traces["p_gb"]),
                        "pump_energy_difference_per_world": np.round(np.abs(ef - ex) / np.maximum(np.abs(ex), 1.0),
                                                                     4).tolist()}
    out["checks"] = {"phase_agreement": check(out["phase_agreement"], PHASE_AGREEMENT_MIN, False)}
    return out


def agreement(args) -> dict:
    """The scripted cases and the oracle, with every check and the one-sided physics."""
    fine = args.exudyn_fine_step_ms * 1e-3 if args.exudyn_fine_step_ms else None
    cases = scripted(args.duration_s, fine, args.mjwarp_fine_case)
    oracle = (oracle_closed_loop(args.oracle_episodes, args.seed, args.workers, args.mjwarp_fine_case)
              if args.oracle_episodes else None)
    checks = {f"{n}.{c}": v for n, row in cases.items() for c, v in row["checks"].items()}
    if oracle is not None:
        checks.update({f"oracle.{c}": v for c, v in oracle["checks"].items()})
    sim = make_sim_config("hydraulic")
    return {
        "benchmark": "sim_agreement", **provenance("cpu"),
        "thresholds": {"joint_rms_of_travel_max": JOINT_RMS_OF_TRAVEL_MAX, "pump_energy_max": PUMP_ENERGY_MAX,
                       "phase_agreement_min": PHASE_AGREEMENT_MIN, "travel_floor": TRAVEL_FLOOR},
        "setup": {
            "control_dt_s": TaskConfig().control_dt_s, "duration_s": args.duration_s,
            "mjwarp_hydraulic": {k: getattr(HydraulicDriveConfig(), k)
                                 for k in HydraulicDriveConfig.__dataclass_fields__},
            "mjwarp_fine": None if args.mjwarp_fine_case is None else {
                k: getattr(args.mjwarp_fine_case, k) for k in ("mechanics_substeps", "circuit_substeps",
                                                               "hydraulic_substep_s")},
            "exudyn_hydraulic": {"step_s": sim.model.step_s, "contact": sim.model.contact.enabled,
                                 "hot_path": sim.hot_path},
            "armature": {j.name: j.armature for j in DEFAULT_SPEC.joints},
            "relief_pressure_pa": float(DEFAULT_SPEC.hydraulic_supply.relief_pressure_pa),
            "relief_band_pa": RELIEF_BAND_PA, "log_pose": list(LOG_POSE),
            "starts": {s: {"hook_target_m": [list(p) for p, _, _ in v], "crane_q": np.round(start_poses(s)[0], 5)
                           .tolist(), "slew_sign": [d for _, _, d in v]} for s, v in STARTS.items()},
        },
        "cases": cases, "oracle": oracle,
        "one_sided": {
            "crane_stake_contact": "mujoco-warp collides the crane's links, jaws and grapple with the bunk stakes; "
                                   "per case mjwarp_stake_contact_steps (control periods with a crane-stake contact "
                                   "per world, seen at the end of each period) and mjwarp_first_stake_contact_step "
                                   "and, over the bunk, without_mjwarp_stake_contact: mujoco-warp with "
                                   "the stakes touching the log only (mjcf.SimOptions.crane_stake_contact=False) "
                                   "against Exudyn, and the stake contact's effect inside mujoco-warp (with against "
                                   "without).",
            "exudyn_step_error": "per case exudyn_step_error: the same metrics between Exudyn at its shipped step "
                                 "and at the fine step.",
            "mjwarp_step_error": "per case mjwarp_step_error: the same metrics between the mujoco-warp env at its "
                                 "shipped sub-stepping and at the fine one (setup.mjwarp_fine), and "
                                 "mjwarp_fine_vs_exudyn: the fine mujoco-warp run against Exudyn.",
        },
        "checks": checks, "pass": all(c["pass"] for c in checks.values()),
    }


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python benchmarks/sim_agreement.py",
                           description="Agreement of the hydraulic mujoco-warp env and the Exudyn hydraulic model "
                                       "(machine as shipped): scripted valve and goal cases, the oracle.")
    p.add_argument("--duration-s", type=cli.positive_float, default=5.04, help="length of each scripted case (s)")
    p.add_argument("--oracle-episodes", type=cli.nonnegative_int, default=16,
                   help="oracle worlds in each simulator (0: no oracle run)")
    p.add_argument("--seed", type=cli.nonnegative_int, default=0, help="episode seed of the oracle run")
    p.add_argument("--workers", type=cli.positive_int, default=2, help="Exudyn worker processes of the oracle run")
    p.add_argument("--exudyn-fine-step-ms", type=cli.nonnegative_float, default=1.0,
                   help="Exudyn step of the step-error runs (ms; 0: none)")
    p.add_argument("--mjwarp-fine-case", type=drive_case, default="12:20:0.125",
                   metavar="MECH:CIRCUIT:SUB_MS",
                   help="mujoco-warp sub-stepping of the step-error runs: MuJoCo steps per physics step, circuit "
                        "steps per MuJoCo step, pressure sub-step in ms (none: no such runs)")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "sim_agreement.json")
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    with cli.refusing():
        dt = TaskConfig().control_dt_s
        if args.duration_s < dt:
            raise cli.CliError(f"--duration-s must be at least one control period ({dt:g} s), got {args.duration_s}")
        if args.exudyn_fine_step_ms:
            cli.refuse_step(args.exudyn_fine_step_ms * 1e-3, dt, "--exudyn-fine-step-ms")
        cli.refuse_unwritable_file(args.json, "--json")
    res = agreement(args)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, res)
    for name, c in res["checks"].items():
        print(f"{name}: {c['value']:.4f} (threshold {c['threshold']}) {'pass' if c['pass'] else 'FAIL'}")
    print(f"{'pass' if res['pass'] else 'FAIL'}; wrote {args.json}")
    return res


if __name__ == "__main__":
    cli.run_main(main)
