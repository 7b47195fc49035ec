"""The Exudyn worlds reproduce five pinned scripted trajectories (tests/exudyn/data/reference_trajectory.json):
any change of the physics or of the coupling shows here first."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.exudyn.reference_trajectory import CASES, PATH, run

REF = json.loads(PATH.read_text())


@pytest.mark.parametrize("name", sorted(CASES))
def test_trajectory_matches_reference(name):
    got = run(*CASES[name])
    ref = REF[name]
    for key in ("p_gb", "p_l", "q"):  # positions (m) / joint values: 1e-3 relative, 1e-4 absolute floor
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-3, atol=1e-4, err_msg=f"{name}: {key}")
    np.testing.assert_allclose(got["H_l"], ref["H_l"], atol=1e-4, err_msg=f"{name}: H_l")
    # chamber pressures: end of the run within 1e-3 relative (grasp cases 3e-3); along the run within 2 % of the
    # chamber's peak. The core's circuit step agrees with the Python test oracle within 1e-9 per step
    # (test_exudyn_hydraulics_core); in the grasp cases (log bouncing in the jaws) the stiff oil columns turn the
    # resulting µm position differences into tens of kPa: measured 0.13 % at the end, 0.95 % peak.
    g, r = np.array(got["pressure"]), np.array(ref["pressure"])
    rtol = 3e-3 if "grasp" in name else 1e-3
    np.testing.assert_allclose(g[-1], r[-1], rtol=rtol, atol=1e3, err_msg=f"{name}: final pressure")
    assert np.all(np.abs(g - r) <= 2e-2 * np.abs(r).max(0) + 1e3), f"{name}: pressure"
    assert got["jaw_contact"] == ref["jaw_contact"]
