"""benchmarks/grasp_failures.py: the per-episode grasp measurements and their summary."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("grasp_failures", ROOT / "benchmarks" / "grasp_failures.py")
gf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gf)


def _row(outcome, dz=None, pinch=0, jaw=None, pg=None, pb=None, min_steps=20):
    return {"outcome": outcome, "success_paper": outcome == "success", "first_two_jaw_contact_step": 5 if dz else -1,
            "offset_at_contact_m": {"dz": dz, "dxy": 0.0} if dz is not None else None, "pinch_steps": pinch,
            "pinched": pinch >= min_steps, "jaw_angle_at_pinch_rad": jaw, "grapple_pressure_at_pinch_pa": pg,
            "boom_rod_pressure_at_pinch_pa": pb, "jaw_misalignment_at_contact_deg": 10.0 if dz else None,
            "tracking_error_before_contact": (0.01 if outcome == "success" else 0.02) if dz else None}


def test_summary_counts_pinches_and_closing_heights():
    rows = [_row("success", 0.10), _row("success", 0.14), _row("success", 0.30, pinch=25, jaw=0.2),
            _row("never_grasped", 0.25, pinch=40, jaw=0.10, pg=26e6, pb=25e6),
            _row("never_grasped", 0.31, pinch=200, jaw=0.14, pg=24e6, pb=26e6),
            _row("never_grasped", None), _row("timeout", 0.2, pinch=5, jaw=0.3)]
    s = gf.summarize(rows)
    assert s["episodes"] == 7 and s["outcomes"] == {"success": 3, "never_grasped": 3, "timeout": 1}
    assert s["success_rate_paper"] == pytest.approx(3 / 7)
    assert (s["never_grasped"], s["never_grasped_pinched"], s["pinched_any_outcome"]) == (3, 2, 3)
    assert s["median_dz_at_contact_m"] == {"success": pytest.approx(0.14), "never_grasped": pytest.approx(0.28)}
    assert s["median_jaw_angle_at_pinch_rad"] == pytest.approx(0.12)
    assert s["median_grapple_pressure_at_pinch_pa"] == pytest.approx(25e6)
    md = gf.table({"hydraulic": s})
    assert "| hydraulic | 7 | 0.429 | 3 | 2 | 3 | 0.14 / 0.28 | 10 / 10 | 0.010 / 0.020 | 0.12 | 25.0 / 25.5 |" in md


def test_jaw_misalignment_geometry():
    import math

    import numpy as np

    left, right = np.array([[0.0, -0.5, 1.0]] * 3), np.array([[0.0, 0.5, 1.2]] * 3)  # jaw tips across y
    yaw = np.array([0.0, math.pi / 2, math.pi / 6])  # log axis along x (straddled), y (along the jaws), 30°
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    assert gf.jaw_misalignment_deg(left, right, quat) == pytest.approx([0.0, 90.0, 30.0], abs=1e-9)


def test_runs_on_two_hydraulic_episodes(tmp_path):
    out = tmp_path / "gf.json"
    result = gf.main(["--episodes", "2", "--num-envs", "2", "--workers", "0", "--backends", "hydraulic",
                      "mjwarp-slow50", "--json", str(out)])
    data = json.loads(out.read_text())
    assert data["summary"]["hydraulic"]["episodes"] == 2 and result["seed"] == 1
    relief_pa = 26.0e6
    for r in data["episodes"]["hydraulic"]:
        assert (r["offset_at_contact_m"] is None) == (r["first_two_jaw_contact_step"] < 0)
        assert r["jaw_misalignment_at_contact_deg"] is None or 0 <= r["jaw_misalignment_at_contact_deg"] <= 90
        assert r["tracking_error_before_contact"] is None or 0 <= r["tracking_error_before_contact"] < 0.5
        assert 0 <= r["pinch_steps"] < 300 and r["pinched"] == (r["pinch_steps"] >= 20)
        if r["pinch_steps"]:
            assert 0.0 < r["grapple_pressure_at_pinch_pa"] <= relief_pa * 1.001
    assert (tmp_path / "gf.md").read_text().startswith("| back-end |")
    low = data["episodes"]["mjwarp-slow50"]  # the low-fi env: same seeded episodes, no hydraulics to report
    assert len(low) == 2 and all(r["grapple_pressure_at_pinch_pa"] is None for r in low)


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        gf.main(["--episodes", "0", "--json", str(tmp_path / "x.json")])
    with pytest.raises(SystemExit):
        gf.main(["--checkpoint", str(tmp_path / "missing.pt"), "--json", str(tmp_path / "x.json")])
    assert not (tmp_path / "x.json").exists()
