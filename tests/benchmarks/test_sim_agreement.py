"""benchmarks/sim_agreement.py: its metrics on made-up runs, and short scripted cases in both simulators."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from fidelity.lowfi.mjwarp import MjWarpSim
from fidelity.spec import DEFAULT_SPEC

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sa():
    spec = importlib.util.spec_from_file_location("benchmark_sim_agreement", ROOT / "benchmarks" / "sim_agreement.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _run(joints, energy, pressures=None):
    steps = len(joints) - 1
    return {"joints": joints, "energy_j": np.asarray(energy, dtype=float),
            "pressures": np.full((steps, joints.shape[1], 2, 6), 5.0e6) if pressures is None else pressures}


def test_differences_are_relative_to_the_reference_travel(sa):
    """Two worlds, 11 samples: j1 of the reference ramps 0 → 1 rad, the other run is 0.01 rad off everywhere: 1 % of
    travel; j2 stands still in both and is off by 0.001 rad: 2 % of the 0.05 rad floor; energies 1000 J vs 990 J
    (world 0) and 500 J vs 500 J: 1.01 %."""
    t = np.linspace(0.0, 1.0, 11)
    b = np.zeros((11, 2, 7))
    b[:, :, 0] = t[:, None]
    a = b.copy()
    a[:, :, 0] += 0.01
    a[:, 1, 1] += 0.001
    d = sa.differences(_run(a, [1000.0, 500.0]), _run(b, [990.0, 500.0]))
    assert d["joint_rms_of_travel"]["j1"] == pytest.approx(0.01)
    assert d["joint_rms_of_travel"]["j2"] == pytest.approx(0.001 / sa.TRAVEL_FLOOR)
    assert d["joint_rms_of_travel_max"] == pytest.approx(0.02)
    assert d["pump_energy_difference"] == pytest.approx(10.0 / 990.0)
    assert sa.check(d["joint_rms_of_travel_max"], 0.02, True)["pass"]
    assert not sa.check(0.0201, 0.02, True)["pass"] and sa.check(0.96, 0.95, False)["pass"]
    p = np.full((10, 2, 2, 6), 11.0e6)
    p[:, :, 0, 2] = 12.0e6  # the jib's chamber A 1 MPa off in a, both chambers' RMS gauge pressure ≈ 11.4 MPa in b
    d = sa.differences(_run(a, [1000.0, 500.0], p), _run(b, [990.0, 500.0], np.full((10, 2, 2, 6), 11.0e6)))
    assert d["pressure_rms_of_gauge"]["jib_tilt"] == pytest.approx(np.sqrt(0.5) * 1.0 / 10.9)
    assert d["pressure_rms_of_gauge"]["slew"] == 0.0


def test_relief_arrivals_count_entries_into_the_band(sa):
    """One world, the slew's chamber A: below, at, at, below, at relief: 2 arrivals; the grapple's chamber B at
    relief from the first sample: 1; the boom's pressure 0.6 MPa under the setting stays out of the band."""
    relief = 26.0e6
    p = np.full((5, 1, 2, 6), 1.0e6)
    p[[1, 2, 4], 0, 0, 0] = relief
    p[:, 0, 1, 5] = relief - 0.1e6
    p[:, 0, 0, 1] = relief - 0.6e6
    assert sa.relief_arrivals(p, relief) == {"slew": 2, "boom_lift": 0, "jib_tilt": 0, "telescope": 0,
                                             "rotator": 0, "grapple": 1}


def test_start_poses_put_the_grapple_where_the_cases_say(sa):
    """Beside the trailer the grapple is outside the bunk's width; over it the jaw tips are below the stake tops,
    inside the bunk's length."""


    b = DEFAULT_SPEC.bunk
    for start in sa.STARTS:
        q, sign = sa.start_poses(start)
        sim = MjWarpSim(len(q), "cpu")
        sim.reset(torch.ones(len(q), dtype=torch.bool), torch.tensor(q, dtype=torch.float32),
                  torch.tensor([sa.LOG_POSE] * len(q), dtype=torch.float32))
        s = sim.state()
        tips = torch.stack([s.p_gl, s.p_gr])
        if start == "beside":
            assert bool((s.p_gb[:, 1].abs() > b.inner_half_width_m + 1.0).all())
        else:
            assert bool((tips[..., 2] < b.stake_top_z_m - 0.3).all())
            assert bool(((s.p_gb[:, 0] > b.x_min_m) & (s.p_gb[:, 0] < b.x_max_m)).all())
            assert bool((s.p_gb[:, 1].abs() < b.inner_half_width_m).all())
        assert set(np.abs(sign)) == {1.0}


def test_scripted_cases_beside_the_bunk_agree_and_the_stake_contact_is_measured(sa):
    """0.72 s of every scripted case on the CPU: beside the bunk (nothing to touch but the end stops) the two
    simulators agree within the benchmark's thresholds; over the bunk mujoco-warp's crane touches a stake in both
    worlds, and its stake contact moves the crane by more than the joint threshold (mujoco-warp with against without
    it), which is what the benchmark reports as physics of one simulator."""
    cases = sa.scripted(0.72, None)
    assert set(cases) == {"beside_valve", "beside_goals", "over_valve", "over_goals"}
    for name in ("beside_valve", "beside_goals"):
        c = cases[name]
        assert c["mjwarp_stake_contact_steps"] == [0, 0], name
        assert c["checks"]["joints"]["pass"] and c["checks"]["pump_energy"]["pass"], (name, c["checks"])
        assert c["pump_energy_b_j"][0] > 1.0e3  # the functions did work
    for name in ("over_valve", "over_goals"):
        c = cases[name]
        assert all(n > 0 for n in c["mjwarp_stake_contact_steps"]), name
        w = c["without_mjwarp_stake_contact"]
        assert w["mjwarp_stake_contact_steps"] == [0, 0]
        assert w["stake_contact_effect_in_mjwarp"]["joint_rms_of_travel_max"] > sa.JOINT_RMS_OF_TRAVEL_MAX
        start = c["start_grapple_m"]
        assert np.abs(np.subtract(start["mjwarp_hydraulic"], start["exudyn_hydraulic"])).max() < 2e-3
