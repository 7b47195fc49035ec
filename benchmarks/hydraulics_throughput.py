"""Actuator throughput: native Python vs reference FMU (FMI 2.0 and 3.0, fmpy) vs Exudyn actuator object.

    python benchmarks/hydraulics_throughput.py [--steps N] [--dt S] [--out PATH]

Measures steps/s and wall time per simulated second for one valve-controlled
cylinder driving a 500 kg mass (standard step + sine valve test), plus the
six-function forwarder circuit on one shared pump.  Writes JSON naming the
machine (CPU model from /proc/cpuinfo, core count).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np

from hydraulics import CylinderConfig, ModelCylinderActuator, SupplyConfig, ValveConfig
from hydraulics.fmu import FmuActuator, reference_cylinder_parameters
from hydraulics.fmus.build import build_fmu
from hydraulics.forwarder import build_forwarder_circuit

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
    circ = build_forwarder_circuit()
    n = circ.n
    pos = np.array([0.0, 0.3, 0.25, 0.75, 0.0, 0.15])
    vel = np.zeros(n)
    t0 = time.perf_counter()
    for k in range(steps):
        u = 0.5 * np.sin(2 * math.pi * 0.5 * k * dt + np.arange(n))
        circ.step(u, pos, vel, dt)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "hydraulics_throughput.json"))
    args = ap.parse_args(argv)
    cfg = CylinderConfig(bore_m=0.08, rod_m=0.05, stroke_m=0.6, valve=ValveConfig(rated_flow_m3_s=50 / 60000))
    supply = SupplyConfig()
    sim_s = args.steps * args.dt
    rows = []

    def record(name, wall, steps, note=""):
        rows.append({"implementation": name, "available": True, "steps": steps, "dt_s": args.dt,
                     "wall_s": wall, "steps_per_s": steps / wall, "us_per_step": 1e6 * wall / steps,
                     "wall_s_per_simulated_s": wall / (steps * args.dt), "note": note})

    native = min(run_single(ModelCylinderActuator(cfg, supply), args.steps, args.dt) for _ in range(args.repeats))
    record("native_cylinder", native, args.steps,
           f"pure Python, {math.ceil(args.dt / cfg.max_substep_s)} backward-Euler substeps x "
           f"{cfg.newton_iterations} Newton iterations")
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
            record(name, wall, args.steps, "C model, same integrator; cost dominated by fmpy/ctypes "
                   + ("setReal/doStep/getReal" if version == 2 else "setFloat64/doStep/getFloat64"))
            row = rows[-1]
        except Exception as exc:  # noqa: BLE001 - report, never fake
            row["note"] = f"FMU path failed: {exc}"
            rows.append(row)
        fmu_rows[version] = row
    fmu_row = fmu_rows[2]
    circ_steps = max(args.steps // 5, 200)
    wall = min(run_circuit(circ_steps, args.dt) for _ in range(args.repeats))
    record("native_forwarder_circuit (6 functions, shared pump)", wall, circ_steps, "per circuit step (6 actuators)")
    rows.append({"implementation": "exudyn_actuator_object", "available": False,
                 "note": "not available yet: the Exudyn forwarder model is written later; no number is reported"})
    ratio = fmu_row["wall_s_per_simulated_s"] / (native / sim_s) if fmu_row.get("available") else None
    ratio3 = (fmu_rows[3]["wall_s_per_simulated_s"] / (native / sim_s)) if fmu_rows[3].get("available") else None
    result = {
        "benchmark": "hydraulics_throughput",
        "machine": {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "python": sys.version.split()[0]},
        "config": {"steps": args.steps, "dt_s": args.dt, "repeats": args.repeats, "timing": "best of repeats",
                   "load": "500 kg mass + 20 kN, valve 0.6 step then 2 Hz sine"},
        "results": rows,
        "fmu_over_native_wall_time_ratio": ratio,
        "fmu3_over_native_wall_time_ratio": ratio3,
        "goal": "FMU path <= 1.5x native wall time per simulated second",
        "goal_met": (ratio is not None and ratio <= 1.5),
    }
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
