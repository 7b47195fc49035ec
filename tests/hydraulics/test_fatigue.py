"""Rainflow counting of pressure cycles against the ASTM E1049-85 worked example and signals with known cycles."""

import numpy as np
import pytest

from hydraulics.fatigue import count_cycles, rainflow_ranges, turning_points


def test_astm_e1049_example():
    """ASTM E1049-85, Fig. 6 / Table 4 (three-point rainflow): ranges 3, 4, 6, 8, 9 with counts 0.5, 1.5, 0.5,
    1.0, 0.5."""
    ranges, counts = rainflow_ranges([-2, 1, -3, 5, -1, 3, -4, 4, -2])
    table = {}
    for r, c in zip(ranges, counts):
        table[float(r)] = table.get(float(r), 0.0) + float(c)
    assert table == {3.0: 0.5, 4.0: 1.5, 6.0: 0.5, 8.0: 1.0, 9.0: 0.5}
    assert count_cycles([-2, 1, -3, 5, -1, 3, -4, 4, -2], 5.0) == 2.0  # ranges 6, 8, 9


def test_a_sampled_sine_has_one_cycle_per_period():
    t = np.linspace(0.0, 10.0, 4001)  # 10 periods of a 1 Hz sine, 10 MPa peak to peak, on a 12 MPa mean
    p = 12e6 + 5e6 * np.sin(2 * np.pi * t)
    assert count_cycles(p, 5e6) == pytest.approx(10.0, abs=0.5)  # the residue's half cycles at both ends
    assert count_cycles(p, 10.5e6) == 0.0  # no cycle exceeds its range
    assert count_cycles(p + 1e5 * np.sin(2 * np.pi * 37 * t), 5e6) == pytest.approx(10.0, abs=0.5)  # ripple ignored


def test_turning_points_and_trivial_signals():
    assert turning_points([0, 1, 1, 2, 1, 1, 0]).tolist() == [0, 2, 0]  # plateaus and monotone runs collapse
    assert count_cycles([], 1.0) == 0.0 and count_cycles([3.0], 1.0) == 0.0
    assert count_cycles([0.0, 6e6], 5e6) == 0.5  # a single rise is a half cycle
    assert count_cycles(np.full(50, 2e6), 0.0) == 0.0
