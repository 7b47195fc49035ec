"""Real-time factor per core of the Exudyn forwarder for the ``ideal``, ``hydraulic`` and ``fmu`` back-ends, with and
without log contact.

One world in this process (one core), the crane driven by a scripted sinusoidal goal trajectory through the servo
layer, the log lying under the grapple (contact runs) — RTF = simulated time / wall time. Each case runs with the
compiled hot path (``fidelity/exudyn/_compiled``, the default) and with the numpy/Python reference path
(``ExudynSimConfig.hot_path = "reference"``); ``--repeat`` runs each case several times and keeps the best
(shared machines).

    python benchmarks/exudyn_throughput.py [--seconds 5] [--repeat 1] [--json out/exudyn_throughput.json]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fidelity.exudyn.actuation import ACTIVE_INDEX
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynWorld
from fidelity.machine import machine_info
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)


def measure(backend: str, contact: bool, seconds: float, step_s: float, hot_path: str = "compiled") -> dict:
    spec = DEFAULT_SPEC
    world = ExudynWorld(spec, replace(make_sim_config(backend, contact=contact, step_s=step_s), hot_path=hot_path))
    compiled = world.coupling is not None  # False also where no C compiler was found
    q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    world.reset(q, np.array([4.0, 0.0, spec.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
    dt = world.control_dt_s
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
    return {"backend": backend, "contact": contact, "hot_path": "compiled" if compiled else "reference", "step_s": step_s, "simulated_s": sim,
            "wall_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None, "completed": ok_steps == n,
            "error": world.error or None}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--step", type=float, default=2e-3, help="Exudyn step = coupling step (s)")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "exudyn_throughput.json", help="result file")
    ap.add_argument("--repeat", type=int, default=1, help="runs per case; the best (fastest) is kept")
    args = ap.parse_args(argv)

    def best(*a, **kw) -> dict:
        runs = [measure(*a, **kw) for _ in range(max(1, args.repeat))]
        return max(runs, key=lambda r: r["real_time_factor"] or 0.0)

    rows = [best(b, c, args.seconds, args.step, hot_path=h) for b in ("ideal", "hydraulic", "fmu") for c in (False, True)
            for h in ("compiled", "reference")]
    for r in rows:
        print(f"{r['backend']:9s} {r['hot_path']:9s} contact={r['contact']!s:5s} RTF {r['real_time_factor']:.1f}x"
              f"{'' if r['completed'] else '  (stopped: ' + str(r['error']) + ')'}")
    out = {"cases": rows, "goal_real_time_factor": 20.0, "machine": machine_info("cpu"),
           "repeat": args.repeat,
           "note": "one world, one process (per-core figure); scripted sinusoidal joint goals; contact = penalty "
                   "contact (fidelity.exudyn.contact), log lying under the grapple; hot_path = compiled C "
                   "(fidelity/exudyn/_compiled) or the numpy/Python reference code; best of `repeat` runs"}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
