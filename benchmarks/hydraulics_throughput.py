"""Actuator throughput: model actuator (hydraulic core via ctypes) vs reference FMU (FMI 2.0 and 3.0, fmpy) vs
the Exudyn crane's compiled actuation step.

    python benchmarks/hydraulics_throughput.py [--steps N] [--dt S] [--out PATH]

Measures steps/s and wall time per simulated second for one valve-controlled
cylinder driving a 500 kg mass (standard step + sine valve test), the
six-function forwarder circuit on one shared pump (``HydraulicCircuit.step``),
and the Exudyn crane's compiled actuation step (kinematics + servo layer + the
same circuit in one C call, 2 ms coupling step).  All three run the same
hydraulic core (``hydraulics/_core/core.c``).  Writes JSON naming the
machine (CPU model from /proc/cpuinfo, core count) to ``--out`` (default ``out/hydraulics_throughput.json``).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np

from fidelity.crane_drives import crane_model_circuit
from fidelity.exudyn.actuation import ActuationConfig, HydraulicActuation
from fidelity.exudyn.model import ExudynForwarderModel, joint_frames
from fidelity.spec import ACTIVE_JOINT_NAMES, DEFAULT_SPEC, JOINT_NAMES
from hydraulics import CylinderConfig, ModelCylinderActuator, SupplyConfig, ValveConfig
from hydraulics.fmu import FmuActuator, reference_cylinder_parameters
from hydraulics.fmus.build import build_fmu
from infra import cli
from infra.files import atomic_write_json
from infra.host import made_by

REPO = pathlib.Path(__file__).resolve().parents[1]  # the checkout (default paths)


def cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run_single(act, steps: int, dt: float) -> float:
    s, v, m, load = 0.2, 0.0, 500.0, 20e3
    act.reset(act.equilibrium_state(load, s))
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        u = 0.6 if t < 0.5 else 0.5 * math.sin(2 * math.pi * 2.0 * t)
        out = act.step(u, s, v, dt)
        v += (out.force - load) / m * dt
        s += v * dt
        if s > 0.55 or s < 0.05:  # stay inside the stroke for long runs
            s = min(max(s, 0.05), 0.55)
            v = 0.0
    return time.perf_counter() - t0


def run_circuit(steps: int, dt: float) -> float:
    circ = crane_model_circuit(DEFAULT_SPEC)
    n = circ.n
    pos = np.array([0.0, 0.3, 0.25, 0.75, 0.0, 0.15])
    vel = np.zeros(n)
    t0 = time.perf_counter()
    for k in range(steps):
        u = 0.5 * np.sin(2 * math.pi * 0.5 * k * dt + np.arange(n))
        circ.step(u, pos, vel, dt)
    return time.perf_counter() - t0


def run_crane_actuation(steps: int, dt: float) -> float | None:
    """The Exudyn crane's compiled actuation step over a slow joint-goal sine; None without the compiled path."""
    act = HydraulicActuation(DEFAULT_SPEC, joint_frames(DEFAULT_SPEC), ActuationConfig(coupling_step_s=dt))
    if act.compiled_step is None:
        return None
    q = np.array([0.0, 0.3, -0.6, 0.5, 0.0, 0.0, 0.0, 0.2, 0.2])
    act.reset(q, ExudynForwarderModel(DEFAULT_SPEC).gravity_torques(q))
    active = [JOINT_NAMES.index(n) for n in ACTIVE_JOINT_NAMES]
    qd = np.zeros(9)
    rate = np.full(7, 0.05)
    goals = [q[active] + 0.05 * np.sin(0.01 * k + np.arange(7)) for k in range(steps)]
    t0 = time.perf_counter()
    for g in goals:
        act.step(g, rate, q, qd, dt)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = cli.ArgumentParser(prog="python benchmarks/hydraulics_throughput.py", description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=cli.positive_int, default=5000,
                    help="integration steps of the single-cylinder test")
    ap.add_argument("--dt", type=cli.positive_float, default=1e-3, help="step (s)")
    ap.add_argument("--repeats", type=cli.positive_int, default=3, help="runs per case; the fastest is kept")
    ap.add_argument("--out", type=pathlib.Path, default=REPO / "out" / "hydraulics_throughput.json",
                    help="result file")
    args = ap.parse_args(argv)
    with cli.refusing():
        cli.refuse_unwritable_file(args.out, "--out")
    cfg = CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000))
    supply = SupplyConfig()
    sim_s = args.steps * args.dt
    rows = []

    def record(name, wall, steps, note=""):
        rows.append({"implementation": name, "available": True, "steps": steps, "dt_s": args.dt,
                     "wall_s": wall, "steps_per_s": steps / wall, "us_per_step": 1e6 * wall / steps,
                     "wall_s_per_simulated_s": wall / (steps * args.dt), "note": note})

    model = min(run_single(ModelCylinderActuator(cfg, supply), args.steps, args.dt) for _ in range(args.repeats))
    record("model_cylinder", model, args.steps,
           f"hydraulic core (C, ctypes) + Python input checks and ActuatorOutput; "
           f"{math.ceil(args.dt / cfg.max_substep_s)} backward-Euler substeps x {cfg.newton_iterations} Newton "
           "iterations")
    fmu_rows = {}
    for version in (2, 3):
        name = ("fmu_cylinder (reference FMU via fmpy FMU2Slave)" if version == 2
                else "fmu_cylinder_fmi3 (reference FMU FMI 3.0 via fmpy FMU3Slave)")
        row = {"implementation": name, "available": False}
        try:
            with tempfile.TemporaryDirectory() as tmp:
                path = build_fmu(tmp, fmi_version=version)
                act = FmuActuator(REPO / "hydraulics" / "fmus" / "hydraulic_cylinder.toml", fmu_path=path,
                                  parameters=reference_cylinder_parameters(cfg, supply))
                wall = min(run_single(act, args.steps, args.dt) for _ in range(args.repeats))
                act.close()
            record(name, wall, args.steps, "the same hydraulic core compiled into the FMU; cost dominated by fmpy "
                   + ("setReal/doStep/getReal" if version == 2 else "setFloat64/doStep/getFloat64"))
            row = rows[-1]
        except Exception as exc:
            row["note"] = f"FMU path failed: {exc}"
            rows.append(row)
        fmu_rows[version] = row
    fmu_row = fmu_rows[2]
    circ_steps = max(args.steps // 5, 200)
    wall = min(run_circuit(circ_steps, args.dt) for _ in range(args.repeats))
    record("model_forwarder_circuit (6 functions, shared pump)", wall, circ_steps, "per circuit step (6 actuators)")
    crane_dt = 2e-3
    crane = [run_crane_actuation(circ_steps, crane_dt) for _ in range(args.repeats)]
    if all(w is not None for w in crane):
        rows.append({"implementation": "exudyn_crane_compiled_actuation (6 functions, shared pump)",
                     "available": True, "steps": circ_steps, "dt_s": crane_dt, "wall_s": min(crane),
                     "steps_per_s": circ_steps / min(crane), "us_per_step": 1e6 * min(crane) / circ_steps,
                     "wall_s_per_simulated_s": min(crane) / (circ_steps * crane_dt),
                     "note": "fwd_actuation_step: kinematics + servo layer + circuit in one C call, per 2 ms step"})
    else:
        rows.append({"implementation": "exudyn_crane_compiled_actuation (6 functions, shared pump)",
                     "available": False, "note": "the compiled Exudyn library could not be built here"})
    ratio = fmu_row["wall_s_per_simulated_s"] / (model / sim_s) if fmu_row.get("available") else None
    ratio3 = (fmu_rows[3]["wall_s_per_simulated_s"] / (model / sim_s)) if fmu_rows[3].get("available") else None
    result = {
        "benchmark": "hydraulics_throughput", **made_by(),
        "machine": {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "python": sys.version.split()[0]},
        "config": {"steps": args.steps, "dt_s": args.dt, "repeats": args.repeats, "timing": "best of repeats",
                   "load": "500 kg mass + 20 kN, valve 0.6 step then 2 Hz sine"},
        "results": rows,
        "fmu_over_model_wall_time_ratio": ratio,
        "fmu3_over_model_wall_time_ratio": ratio3,
    }
    out = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, result)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(cli.run_main(main))
