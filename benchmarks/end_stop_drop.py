"""Drop a mass onto the library's default cylinder end stop with explicit coupling and report the energy it gains.

``python benchmarks/end_stop_drop.py [--masses-kg 300 500] [--steps-s 5e-3 2e-3] [--drop-m 0.1] [--json OUT]``

Explicit coupling as in :class:`hydraulics.actuator.ModelCylinderActuator`: once per coupling step h the stop force
``end_stop_force(x + v·h, v, ...)`` is evaluated from the state at the start of the step and held constant while the
mechanics integrate the step exactly (constant force, gravity along −x). The mass starts at rest ``--drop-m`` above
the lower stroke end (x = 0); its energy E = ½·m·v² + m·g·x should never exceed the initial one. Reported per
(mass, step): the largest energy gain over ``--duration-s`` (J), the largest speed (m/s) and the stability number
ω·h (ω = √(k/m); explicit coupling needs ω·h < 2 for the spring alone, less with damping).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from hydraulics.components import EndStopConfig, end_stop_force
from infra import cli
from infra.cli import ArgumentParser, positive_float, refuse_unwritable_file, refusing
from infra.files import atomic_write_text
from infra.host import provenance

GRAVITY_M_S2 = 9.81


def drop(mass_kg: float, step_s: float, drop_m: float = 0.1, duration_s: float = 1.0,
         stop: EndStopConfig = EndStopConfig(), stroke_m: float = 1.0) -> dict:
    """Energy gain (J), peak speed (m/s) and ω·h of one drop onto the lower end stop (x = 0) of a stroke."""
    x, v = drop_m, 0.0
    e0 = mass_kg * GRAVITY_M_S2 * x
    gain_j, peak_speed = 0.0, 0.0
    for _ in range(int(round(duration_s / step_s))):
        f = end_stop_force(x + v * step_s, v, 0.0, stroke_m, stop) - mass_kg * GRAVITY_M_S2
        a = f / mass_kg
        x, v = x + v * step_s + 0.5 * a * step_s ** 2, v + a * step_s
        if not (math.isfinite(x) and math.isfinite(v)):
            return {"energy_gain_j": math.inf, "peak_speed_m_s": math.inf, "omega_h": None, "diverged": True}
        energy = 0.5 * mass_kg * v * v + mass_kg * GRAVITY_M_S2 * x
        gain_j, peak_speed = max(gain_j, energy - e0), max(peak_speed, abs(v))
    return {"mass_kg": mass_kg, "step_s": step_s, "energy_gain_j": gain_j, "peak_speed_m_s": peak_speed,
            "impact_speed_m_s": math.sqrt(2 * GRAVITY_M_S2 * drop_m),
            "omega_h": math.sqrt(stop.stiffness / mass_kg) * step_s,
            "damping_h_over_m": stop.damping * step_s / mass_kg, "diverged": False}


def main(argv: list[str] | None = None) -> None:
    p = ArgumentParser(prog="python benchmarks/end_stop_drop.py", description=__doc__.splitlines()[0])
    p.add_argument("--masses-kg", type=positive_float, nargs="+", default=[300.0, 500.0])
    p.add_argument("--steps-s", type=positive_float, nargs="+", default=[5e-3, 2e-3], help="coupling steps (s)")
    p.add_argument("--drop-m", type=positive_float, default=0.1, help="start height above the stop (m)")
    p.add_argument("--duration-s", type=positive_float, default=1.0)
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    if args.json:
        with refusing():
            refuse_unwritable_file(args.json, "--json")
    stop = EndStopConfig()
    rows = [drop(m, h, args.drop_m, args.duration_s, stop) for m in args.masses_kg for h in args.steps_s]
    result = {**provenance("cpu"), "end_stop": {"stiffness_n_m": stop.stiffness, "damping_n_s_m": stop.damping,
                           "cushion_m": stop.cushion_length}, "drop_m": args.drop_m, "duration_s": args.duration_s,
              "results": rows}
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, text + "\n")


if __name__ == "__main__":
    cli.run_main(main)
