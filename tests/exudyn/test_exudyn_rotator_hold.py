"""The hydraulic rotator of the Exudyn crane holds still once the log is in the bunk (the check of
``tests/fidelity/test_rotator_hold.py`` on the Exudyn back-end, the same oracle and bounds)."""

from __future__ import annotations

from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from tests.fidelity import test_rotator_hold as hold


def test_exudyn_hydraulic_rotator_does_not_cycle_to_relief_with_the_log_in_the_bunk():
    """One episode (seed 0) loads, releases and retracts; before the fix the rotator sat at 26 MPa while the jaws
    opened and then swung with its chambers alternating between about 0 and 24 MPa."""
    env = ExudynVecEnv(1, make_sim_config("hydraulic"), workers=0, seed=0)
    try:
        hold.assert_rotator_holds(*hold.rotator_hold_record(env, env.max_episode_length - 5))
    finally:
        env.close()
