"""The hydraulic core against Exudyn's ObjectConnectorHydraulicActuatorSimple on the boom-lift cylinder
(benchmarks/hydraulic_crosscheck.py): matched parameters, valve steps ±0.5, stroke and both pressures agree."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("hydraulic_crosscheck", ROOT / "benchmarks" / "hydraulic_crosscheck.py")
hc = importlib.util.module_from_spec(_spec)
sys.modules["hydraulic_crosscheck"] = hc  # dataclasses resolve their module through sys.modules
_spec.loader.exec_module(hc)

#: bounds of the production coupling (core at h = 1 ms vs Exudyn converged at 0.25 ms), relative to range
RMS_BOUND = 0.05
MAX_BOUND = 0.08


@pytest.fixture(scope="module")
def runs():
    cfg = hc.CrosscheckConfig()
    return {"cfg": cfg, "core": hc.run_core(cfg, 1e-3), "core_fine": hc.run_core(cfg, 1e-4),
            "exudyn": hc.run_exudyn_actuator(cfg, 2.5e-4)}


def test_static_initialisations_agree(runs):
    a, b = runs["core"], runs["exudyn"]
    # virtual-work load of (a) == distance-constraint load of (b)
    assert a["load_n"] == pytest.approx(b["load_n"], rel=1e-6)
    assert a["initial_pressure_a_pa"] == pytest.approx(b["initial_pressure_a_pa"], rel=1e-6)
    assert a["initial_pressure_b_pa"] == pytest.approx(b["initial_pressure_b_pa"], rel=1e-9)
    # both hold the boom still during the 0.2 s hold
    hold = a["time_s"] < 0.2
    for r in (a, b):
        assert np.ptp(r["stroke_m"][hold]) < 1e-6
        assert np.ptp(r["pressure_a_pa"][hold]) < 1e3


def test_scenario_stays_in_the_common_validity_range(runs):
    """No end stop, no relief, no cavitation: the features that only the core has stay inactive."""
    a, b = runs["core"], runs["exudyn"]
    cfg, cyl = runs["cfg"], hc.lift_cylinder_config()
    assert a["max_end_stop_force_n"] == 0.0
    for r in (a, b):
        assert 0.0 < r["stroke_m"].min() and r["stroke_m"].max() < cyl.stroke_m
        for k in ("pressure_a_pa", "pressure_b_pa"):
            assert r[k].max() < 0.9 * cfg.supply_pressure_pa
            assert r[k].min() > 1.0e5
    # the valve moves the boom: lift then lower
    assert b["stroke_m"][b["time_s"] == 1.0][0] - b["stroke_m"][0] > 0.03
    assert b["stroke_m"][-1] < b["stroke_m"][b["time_s"] == 1.5][0] - 0.02


def test_core_matches_exudyn_within_5_percent(runs):
    d = hc.compare(runs["core"], runs["exudyn"])
    for k in hc.SIGNALS:
        assert d[k]["rms_rel"] < RMS_BOUND, (k, d[k])
        assert d[k]["max_rel"] < MAX_BOUND, (k, d[k])
    # the stroke agrees much closer than the pressures
    assert d["stroke_m"]["rms_rel"] < 0.01


def test_the_coupling_step_does_not_matter(runs):
    """With the core's mass-conserving coupling (chambers corrected for the motion the solver made) the 1 ms and the
    0.1 ms coupling step both sit on the implicit Exudyn element, and on each other."""
    for run in ("core", "core_fine"):
        d = hc.compare(runs[run], runs["exudyn"])
        for k in hc.SIGNALS:
            assert d[k]["rms_rel"] < 0.005, (run, k, d[k])
            assert d[k]["max_rel"] < 0.015, (run, k, d[k])
    steps = hc.compare(runs["core"], runs["core_fine"])
    for k in hc.SIGNALS:
        assert steps[k]["rms_rel"] < 0.002, (k, steps[k])


def test_ringing_frequency_agrees(runs):
    cfg = runs["cfg"]
    fa, fb = hc.ringing(runs["core"], cfg), hc.ringing(runs["exudyn"], cfg)
    for k in hc.SIGNALS:
        assert math.isfinite(fb[k]) and 2.0 < fb[k] < 20.0
        assert fa[k] == pytest.approx(fb[k], rel=0.02)


def test_a_mismatched_bulk_modulus_fails_the_check(runs):
    """2× oil bulk modulus in the Exudyn element only: the comparison must exceed the 5 % bound."""
    cfg = hc.CrosscheckConfig(exudyn_bulk_modulus_scale=2.0)
    wrong = hc.run_exudyn_actuator(cfg, 2.5e-4)
    d = hc.compare(runs["core"], wrong)
    assert max(d[k]["rms_rel"] for k in ("pressure_a_pa", "pressure_b_pa")) > RMS_BOUND
    f_wrong, f_core = hc.ringing(wrong, cfg)["pressure_a_pa"], hc.ringing(runs["core"], cfg)["pressure_a_pa"]
    assert f_wrong > 1.1 * f_core  # stiffer oil rings faster


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="exudyn_bulk_modulus_scale"):
        hc.CrosscheckConfig(exudyn_bulk_modulus_scale=0.0)
    with pytest.raises(ValueError, match="back_pressure_pa"):
        hc.CrosscheckConfig(back_pressure_pa=30e6)
