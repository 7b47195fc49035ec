"""Real-time factor per core of the Exudyn forwarder for the ``ideal``, ``hydraulic`` and ``fmu`` back-ends, with and
without log contact.

One world in this process (one core), the crane driven by a scripted sinusoidal goal trajectory through the servo
layer, the log lying under the grapple (contact runs) — RTF = simulated time / wall time. Each case runs with the
compiled hot path (``fidelity/native``, the default) and with the numpy/Python reference path
(``fidelity.exudyn_sim.with_native(config, False)``); ``--repeat`` runs each case several times and keeps the best
(shared machines).

    python benchmarks/exudyn_throughput.py [--seconds 5] [--repeat 1] [--json benchmarks/results/exudyn_throughput.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from fidelity.exudyn_actuation import ACTIVE_INDEX
from fidelity.exudyn_env import make_sim_config
from fidelity.exudyn_sim import ExudynWorld, with_native
from fidelity.machine import machine_info
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD


def measure(backend: str, contact: bool, seconds: float, step_s: float, native: bool = True, **actuation) -> dict:
    spec = DEFAULT_SPEC
    world = ExudynWorld(spec, with_native(make_sim_config(backend, contact=contact, step_s=step_s, **actuation), native))
    compiled = world.coupling is not None
    q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    world.reset(q, np.array([4.0, 0.0, spec.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
    dt = world.cfg.control_dt_s
    n = int(round(seconds / dt))
    amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
    q0 = q[list(ACTIVE_INDEX)]
    t0 = time.perf_counter()
    ok_steps = 0
    for k in range(n):
        world.set_goal(q0 + amp * np.sin(2 * np.pi * 0.1 * k * dt))
        if not world.step():
            break
        ok_steps += 1
    wall = time.perf_counter() - t0
    world.close()
    sim = ok_steps * dt
    return {"backend": backend, "contact": contact, "native": compiled, "step_s": step_s, "simulated_s": sim,
            "wall_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None, "completed": ok_steps == n,
            "error": world.error or None, **actuation}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--step", type=float, default=2e-3, help="Exudyn step = coupling step (s)")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/exudyn_throughput.json"))
    ap.add_argument("--repeat", type=int, default=1, help="runs per case; the best (fastest) is kept")
    args = ap.parse_args(argv)

    def best(*a, **kw) -> dict:
        runs = [measure(*a, **kw) for _ in range(max(1, args.repeat))]
        return max(runs, key=lambda r: r["real_time_factor"] or 0.0)

    rows = [best(b, c, args.seconds, args.step, native=n) for b in ("ideal", "hydraulic", "fmu") for c in (False, True)
            for n in (True, False)]
    # the library's HydraulicCircuit.step instead of the fast one-pass step (fidelity.exudyn_hydraulics_fast)
    rows += [best("hydraulic", c, args.seconds, args.step, native=False, fast_hydraulics=False) for c in (False, True)]
    for r in rows:
        lib = " (library circuit step)" if r.get("fast_hydraulics") is False else ""
        path = "compiled" if r["native"] else "numpy   "
        print(f"{r['backend']:9s} {path}{lib} contact={r['contact']!s:5s} RTF {r['real_time_factor']:.1f}x"
              f"{'' if r['completed'] else '  (stopped: ' + str(r['error']) + ')'}")
    out = {"cases": rows, "goal_real_time_factor": 20.0, "machine": machine_info("cpu"),
           "repeat": args.repeat,
           "note": "one world, one process (per-core figure); scripted sinusoidal joint goals; contact = penalty "
                   "contact (fidelity.exudyn_contact), log lying under the grapple; native = compiled hot path "
                   "(fidelity/native) vs the numpy/Python reference path; best of `repeat` runs"}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
