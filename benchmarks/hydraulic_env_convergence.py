"""Convergence check of the hydraulic mujoco-warp env: which MuJoCo step and hydraulic sub-cycling to run.

Each case is ``MECH:CIRCUIT:SUB_MS`` — MuJoCo steps per physics step of the task (``mechanics_substeps``; the MuJoCo
step is 30 ms / MECH), circuit steps per MuJoCo step (``circuit_substeps``) and the core's pressure sub-step in ms
(``hydraulic_substep_s``). Every case runs the same two 2 s scripts in the batched env (``--device``, one world
per start pose, crane in the air, no contact):

* ``valve``: valve commands set directly (``valve_override``): two functions opening, all six full open (the pump's
  flow sharing saturates; the jib's load overruns and cavitates its rod-less chamber), all reversed, all closed (the
  oil columns ring), then sines of different frequencies per function;
* ``servo``: joint goals ramped at the spec's action speeds through the servo layer (out, back, hold).

A case is compared with the reference case (``--reference``, finest): joint error = the largest |q − q_ref| over
time, worlds and active joints relative to that joint's travel in the reference run (jaws: each); energy error =
the largest relative difference of a world's pump energy over the script. A case agrees when both are at most
``--tolerance`` (2 %) in both scripts. Chamber pressures, sampled at the end of every control period, are reported
too (RMS difference over time relative to the reference's RMS gauge pressure, worst chamber): they include the phase
of the ringing, so they are not part of the criterion. The reference's own uncertainty is the same comparison with
``--reference-check`` (twice its circuit step, which dominates: halving the MuJoCo step changes the result far
less). The chosen setting is the cheapest agreeing case: fewest MuJoCo steps per
control period, then fewest circuit steps, then the longest pressure sub-step.

    python benchmarks/hydraulic_env_convergence.py [--device cpu] [--cases 2:30:0.5 ...]
        [--json benchmarks/results/hydraulic_env_convergence.json]
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from fidelity.lowfi.hydraulics.crane import FUNCTIONS, HydraulicDriveConfig
from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.task import TaskConfig
from infra import cli
from infra.cli import ArgumentParser, CliError, positive_float, refuse_missing_cuda, refuse_unwritable_file, refusing
from infra.files import atomic_write_json
from infra.host import provenance

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASES = ("1:30:1", "1:60:0.5", "1:120:0.25", "2:10:1", "2:15:1", "2:20:1", "2:20:0.5", "2:30:0.5",
                 "2:60:0.25", "3:10:1", "3:20:0.5", "10:3:1")
#: crane joints (9) of the start poses; the hook hangs straight (j5 set below), the log lies far away
START_POSES = np.array([[0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3],
                        [0.5, 0.3, -0.2, 1.0, 0.0, 0.0, 0.5, 0.0, 0.0],
                        [-0.6, -0.1, 0.3, 0.2, 0.0, 0.0, 2.0, -0.5, -0.5],
                        [0.2, 0.2, 0.0, 0.8, 0.0, 0.0, 1.5, 0.2, 0.2]])
START_POSES[:, 4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + START_POSES[:, 1] + START_POSES[:, 2])
LOG_POSE = (3.0, -4.0, 0.15, 1.0, 0.0, 0.0, 0.0)
TANK_PA = 1.0e5


def parse_case(text: str) -> tuple[int, int, float]:
    """``"MECH:CIRCUIT:SUB_MS"`` → (mechanics_substeps, circuit_substeps, hydraulic_substep_s)."""
    try:
        mech, circ, sub = text.split(":")
        case = int(mech), int(circ), float(sub) * 1e-3
    except ValueError:
        raise CliError(f"case {text!r}: expected MECH:CIRCUIT:SUB_MS, e.g. 1:30:1") from None
    if case[0] < 1 or case[1] < 1 or not (math.isfinite(case[2]) and case[2] > 0):
        raise CliError(f"case {text!r}: step counts must be >= 1 and the sub-step finite and > 0")
    return case


def case_name(case: tuple[int, int, float]) -> str:
    return f"{case[0]}:{case[1]}:{case[2] * 1e3:g}"


def valve_script(t: float) -> np.ndarray:
    """Valve commands (6, FUNCTIONS order) at time t (s) of the valve script."""
    u = np.zeros(6)
    if t < 0.3:
        u[[1, 3, 5]] = (0.6, 0.8, -0.5)
    elif t < 0.6:
        u[:] = 1.0
    elif t < 0.9:
        u[:] = -0.7
    elif 1.2 <= t < 1.6:
        u[:] = 0.8 * np.sin(2 * np.pi * np.array([1.0, 1.5, 2.0, 2.5, 1.2, 3.0]) * (t - 1.2))
    return u


def servo_script(t: float) -> np.ndarray:
    """Joint-goal rate (7 active joints, share of the spec's action speed) at time t (s) of the servo script."""
    sign = np.array([1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
    if t < 0.6:
        return sign
    if t < 1.2:
        return -sign
    return np.zeros(7)


def run_case(case: tuple[int, int, float], script: str, duration_s: float, device: str) -> dict:
    """One script in one case: joints (steps, worlds, 7), pressures (steps, worlds, 2, 6), pump energy per world."""
    mech, circ, sub = case
    task = TaskConfig()
    n = len(START_POSES)
    sim = MjWarpSim(n, device, actuators="hydraulic",
                    hydraulic=HydraulicDriveConfig(mechanics_substeps=mech, circuit_substeps=circ,
                                                   hydraulic_substep_s=sub))
    sim.reset(torch.ones(n, dtype=torch.bool, device=sim.device),
              torch.tensor(START_POSES, dtype=torch.float32, device=sim.device),
              torch.tensor([LOG_POSE] * n, dtype=torch.float32, device=sim.device))
    dt = task.control_dt_s
    speed = torch.tensor(DEFAULT_SPEC.action_speed, dtype=torch.float32, device=sim.device)
    goal = sim.state().q.clone()
    joints, pressures, energy = [], [], np.zeros(n)
    t0 = time.perf_counter()
    for k in range(round(duration_s / dt)):
        t = k * dt
        if script == "valve":
            sim.hydraulics.valve_override.assign(np.tile(valve_script(t), (n, 1)))
            goal = sim.state().q.clone()
        else:
            rate = torch.tensor(servo_script(t), dtype=torch.float32, device=sim.device)
            goal = goal + rate * speed * dt
        sim.set_goals(goal)
        sim.step()
        joints.append(sim.state().q.cpu().numpy().astype(float))
        pressures.append(sim.pressures().cpu().numpy())
        energy += sim.energy().cpu().numpy()
    wall = time.perf_counter() - t0
    bad = int(sim.bad_worlds().sum())
    return {"joints": np.array(joints), "pressures": np.array(pressures), "energy_j": energy, "wall_s": wall,
            "bad_worlds": bad}


def compare(run: dict, ref: dict) -> dict:
    """Joint, energy and pressure errors of a run against the reference run (see the module docstring)."""
    q, qr = run["joints"], ref["joints"]
    travel = np.maximum(qr.max(axis=0) - qr.min(axis=0), 1e-3)  # (worlds, 7)
    joint = np.abs(q - qr).max(axis=0) / travel
    energy = np.abs(run["energy_j"] - ref["energy_j"]) / np.maximum(np.abs(ref["energy_j"]), 1.0)
    p, pr = run["pressures"], ref["pressures"]
    pressure = np.sqrt(((p - pr) ** 2).mean(axis=0)) / np.sqrt(((pr - TANK_PA) ** 2).mean(axis=0))
    return {"joint_error": float(joint.max()), "joint_error_per_joint": joint.max(axis=0).round(5).tolist(),
            "energy_error": float(energy.max()), "pressure_rms_error": float(pressure.max()),
            "pressure_rms_error_per_function": pressure.max(axis=(0, 1)).round(4).tolist()}


def main(argv: list[str] | None = None) -> dict:
    p = ArgumentParser(prog="python benchmarks/hydraulic_env_convergence.py",
                       description="Choose the MuJoCo step and hydraulic sub-cycling of the hydraulic mujoco-warp env "
                                   "by convergence against a fine reference.")
    p.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), help="MECH:CIRCUIT:SUB_MS cases")
    p.add_argument("--reference", default="120:4:0.0625", help="the finest case (MECH:CIRCUIT:SUB_MS)")
    p.add_argument("--reference-check", default="120:2:0.125",
                   help="a case the reference is compared with, to state its own uncertainty")
    p.add_argument("--duration-s", type=positive_float, default=2.0, help="length of each script (s)")
    p.add_argument("--tolerance", type=positive_float, default=0.02, help="agreement bound (relative)")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "hydraulic_env_convergence.json")
    args = p.parse_args(argv)
    with refusing():
        cases = [parse_case(c) for c in args.cases]
        reference, check = parse_case(args.reference), parse_case(args.reference_check)
        refuse_missing_cuda(args.device)
        refuse_unwritable_file(args.json, "--json")
    scripts = ("valve", "servo")
    ref = {s: run_case(reference, s, args.duration_s, args.device) for s in scripts}
    rows = []
    for case in [check, *cases]:
        row = {"case": case_name(case), "mechanics_substeps": case[0], "circuit_substeps": case[1],
               "hydraulic_substep_s": case[2], "mujoco_steps_per_control": TaskConfig().physics_steps_per_control
               * case[0], "circuit_steps_per_control": TaskConfig().physics_steps_per_control * case[0] * case[1]}
        for s in scripts:
            run = run_case(case, s, args.duration_s, args.device)
            row[s] = {**compare(run, ref[s]), "wall_s": round(run["wall_s"], 3), "bad_worlds": run["bad_worlds"]}
        row["agrees"] = all(row[s]["joint_error"] <= args.tolerance and row[s]["energy_error"] <= args.tolerance
                            and row[s]["bad_worlds"] == 0 for s in scripts)
        rows.append(row)
        print(f"{row['case']:>10}: " + "  ".join(
            f"{s} joints {row[s]['joint_error']:.4f} energy {row[s]['energy_error']:.4f} "
            f"pressure {row[s]['pressure_rms_error']:.3f}" for s in scripts) + f"  agrees {row['agrees']}",
            flush=True)
    candidates = [r for r in rows[1:] if r["agrees"]]
    chosen = min(candidates, key=lambda r: (r["mujoco_steps_per_control"], r["circuit_steps_per_control"],
                                            -r["hydraulic_substep_s"]), default=None)
    result = {"benchmark": "hydraulic_env_convergence", "reference": case_name(reference),
              "reference_check": rows[0], "tolerance": args.tolerance, "duration_s": args.duration_s,
              "worlds": len(START_POSES), "functions": list(FUNCTIONS), "cases": rows[1:],
              "chosen": chosen["case"] if chosen else None,
              "reference_energy_j": {s: ref[s]["energy_j"].round(1).tolist() for s in scripts},
              **provenance(args.device)}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, result)
    print(f"chosen: {result['chosen']} (wrote {args.json})")
    return result


if __name__ == "__main__":
    cli.run_main(main)
