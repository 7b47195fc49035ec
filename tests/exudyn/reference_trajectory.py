"""Fixed scripted trajectories of the Exudyn forwarder, used to pin the physics of the fast code paths.

``python -m tests.exudyn.reference_trajectory`` regenerates ``tests/exudyn/data/reference_trajectory.json``
(generated with the default configuration; do not regenerate it unless the physics is meant to change, and say
so in CHANGELOG.md).
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

from fidelity.exudyn.actuation import ACTIVE_INDEX
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynWorld
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

PATH = pathlib.Path(__file__).parent / "data" / "reference_trajectory.json"
CASES = {"hydraulic_contact": ("hydraulic", True), "ideal_contact": ("ideal", True),
         "hydraulic_free": ("hydraulic", False), "hydraulic_grasp": ("hydraulic", True, True),
         "ideal_grasp": ("ideal", True, True)}
N_CONTROL = 20  # 1.8 s at 0.09 s


Q0 = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])  # crane joints of the scripted scenario


def reset_scenario(world: ExudynWorld, grasp: bool) -> np.ndarray:
    """Reset ``world`` to the scripted scenario (hanging grapple, log on the ground 4 m out, or — ``grasp`` —
    0.4 m under the grapple across the jaws); returns the 9 crane joints used."""
    q = Q0.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    world.reset(q, np.array([4.0, 0.0, DEFAULT_SPEC.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
    if grasp:
        tcp = world.state_row()["p_gb"]
        c = np.cos(np.pi / 4)
        world.reset(q, np.array([tcp[0], tcp[1], tcp[2] - 0.4, c, 0.0, 0.0, c]))
    return q


def run(backend: str, contact: bool, grasp: bool = False, n_control: int = N_CONTROL, **actuation) -> dict[str, list]:
    """The benchmark's scripted sinusoidal goals with closing jaws; ``grasp``: the log starts 0.4 m under the
    grapple, across the jaws, and falls into them (log vs grapple/jaw boxes), the crane slewing slowly."""
    world = ExudynWorld(DEFAULT_SPEC, make_sim_config(backend, contact=contact, **actuation))
    q = reset_scenario(world, grasp)
    dt = world.control_dt_s
    amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
    q0 = q[list(ACTIVE_INDEX)]
    rows: dict[str, list] = {"p_gb": [], "p_l": [], "H_l": [], "q": [], "pressure": [], "jaw_contact": []}
    for k in range(n_control):
        goal = q0 + (0.2 if grasp else 1.0) * amp * np.sin(2 * np.pi * 0.3 * k * dt)
        goal[5:] = -0.3 + 0.6 * min(k / n_control, 1.0)  # close the jaws
        world.set_goal(goal)
        assert world.step(), world.error
        r = world.state_row()
        for key in rows:
            rows[key].append(np.asarray(r[key], dtype=float).tolist())
    world.close()
    return rows


def main() -> None:
    out = {name: run(*case) for name, case in CASES.items()}
    PATH.parent.mkdir(parents=True, exist_ok=True)
    PATH.write_text(json.dumps(out) + "\n")
    print("wrote", PATH)


if __name__ == "__main__":
    main()
