"""The hydraulic coupling converges with the step and stays quiet in stick: the pressure ringing after a valve closes
(boom lift, jib tilt, grapple) and the telescope's friction reversals at the default 2 ms step against 0.5 ms, and
closed-valve joint-velocity sign changes at 2 ms (the friction linearized at the predicted end-of-step rate with
the secant slope; a tangent there chatters); the jaw synchronization acts on the differential mode only."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynWorld
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD

REST_Q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])


def _rest_world(step_s: float, substep_s: float, **actuation) -> ExudynWorld:
    cfg = make_sim_config("hydraulic", contact=False, step_s=step_s)
    w = ExudynWorld(DEFAULT_SPEC, replace(cfg, actuation=replace(cfg.actuation, hydraulic_substep_s=substep_s,
                                                                 **actuation)))
    q = REST_Q.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])  # grapple hanging
    w.reset(q, np.array([4.0, 0.0, DEFAULT_SPEC.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
    return w


def _ringing_peaks(step_s: float, substep_s: float, function: int, n_peaks: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Times (s after closing) and heights (Pa above the final value) of the first ``n_peaks`` pressure maxima of
    the loaded (B) chamber after the valve, opened at 0.6 for 0.5 s, closes."""
    w = _rest_world(step_s, substep_s)
    u = np.zeros(6)
    n_open, n = round(0.5 / step_s), round(2.2 / step_s)  # the sixth maximum comes 1.5 s after closing
    p = []
    for k in range(n):
        u[function] = 0.6 if k < n_open else 0.0
        w.act.valve_override = u.copy()
        assert w.model.advance(step_s), w.model.solver_error
        if k >= n_open:
            p.append(w.act.last.pressure_b_pa[function])
    x = np.array(p) - np.mean(p[int(0.8 * len(p)):])
    i = np.arange(1, len(x) - 1)
    peaks = i[(x[i] > x[i - 1]) & (x[i] >= x[i + 1]) & (x[i] > 0)][:n_peaks]
    return (peaks + 1) * step_s, x[peaks]


@pytest.mark.parametrize("function", [1, 2, 5])  # boom lift, jib tilt, grapple: lightly damped (ζ ≈ 0.01-0.05)
def test_ringing_converges_at_the_default_step(function):
    """The first six pressure maxima after the valve closes (boom, jib: ≈ 1.6 s of ringing, the amplitude decaying
    by 40 % to 70 %; grapple: 0.3 s at 20 Hz, by 90 %) at the default 2 ms step against 0.5 ms: heights within 2 %
    of the first one, times within one 2 ms step. A friction force held at the start-of-step rate damped the boom's
    ringing 15 % more at 2 ms; the jaw synchronization pulling both jaws towards a predicted mean, and the chambers
    integrated with β held at the sub-step's end pressure, left the grapple's ringing 11 % less damped."""
    t2, x2 = _ringing_peaks(2e-3, 2.5e-4, function)
    t05, x05 = _ringing_peaks(5e-4, 1.25e-4, function)
    assert len(x2) == len(x05) == 6
    assert x05[-1] < 0.7 * x05[0]  # it does decay
    np.testing.assert_allclose(x2, x05, atol=0.02 * x05[0])
    np.testing.assert_allclose(t2, t05, atol=2e-3)


def test_closed_valves_do_not_chatter_at_the_default_step():
    """Valves closed at rest for 2 s at h = 2 ms: joint velocities of boom lift, telescope and jaw change sign on
    at most 2 % of the steps, the rotator (lightest load) on at most 3 %; no joint creeps faster than 1 mm/s."""
    w = _rest_world(2e-3, 2.5e-4)
    w.act.valve_override = np.zeros(6)
    v = []
    for _ in range(1000):
        assert w.model.advance(2e-3), w.model.solver_error
        v.append(w.model.crane_qd().copy())
    v = np.array(v)[250:]
    for j, bound in ((1, 0.02), (3, 0.02), (6, 0.03), (7, 0.02)):
        s = np.sign(v[:, j])
        share = float(((s[1:] != s[:-1]) & (s[1:] != 0)).mean())
        assert share <= bound, (j, share)
    assert np.abs(v[:, [1, 3, 6, 7]]).max() < 1e-3


def _telescope_rate_extrema(step_s: float, substep_s: float, **actuation) -> np.ndarray:
    """The first three extrema of the telescope's rate (m/s) after its valve, opened at 0.6 for 0.5 s, closes."""
    w = _rest_world(step_s, substep_s, **actuation)
    u = np.zeros(6)
    n_open, n = round(0.5 / step_s), round(0.65 / step_s)
    v = []
    for k in range(n):
        u[3] = 0.6 if k < n_open else 0.0
        w.act.valve_override = u.copy()
        assert w.model.advance(step_s), w.model.solver_error
        if k >= n_open:
            v.append(w.model.crane_qd()[3])
    v = np.array(v)
    i = np.arange(1, len(v) - 1)
    ext = i[((v[i] > v[i - 1]) & (v[i] >= v[i + 1])) | ((v[i] < v[i - 1]) & (v[i] <= v[i + 1]))]
    return v[ext[:3]]


def test_telescope_friction_reversals_converge_with_the_corrector():
    """The telescope (seal friction 300-450 N against its oil column; extension, grapple chain and the 200 kg
    armature on its slide) rings after its valve closes, its rate reversing through the friction's 1 mm/s band: at
    the default step with the corrector (steps solved again with the actuators at the solved rates where the
    rates missed) the first three rate extrema are within 2 %, 3 % and 15 % of the 0.5 ms ones. With the armature
    on the slide this response's reversals are slow enough for the predictor alone too (within 3 %)."""
    fine = _telescope_rate_extrema(5e-4, 1.25e-4)
    corrected = _telescope_rate_extrema(2e-3, 2.5e-4)
    predicted = _telescope_rate_extrema(2e-3, 2.5e-4, rate_tolerance=float("inf"))
    assert fine[0] < 0 < fine[1] and fine[2] < 0
    rel = lambda x: np.abs(x / fine - 1.0)  # noqa: E731
    assert rel(corrected)[0] < 0.02 and rel(corrected)[1] < 0.03 and rel(corrected)[2] < 0.15, corrected / fine
    assert rel(predicted).max() < 0.03, predicted / fine


def test_jaw_synchronization_stiffens_only_the_differential_mode():
    """Valves closed, the jaws given equal rates: their mean moves as without the linkage (it acts only on their
    difference); given opposite rates, the linkage pulls them back together (the grapple cylinder alone cannot: it
    sees only their sum)."""
    runs = {}
    for sync in (True, False):
        for mode, qd0 in (("common", (0.2, 0.2)), ("differential", (0.2, -0.2))):
            kw = {} if sync else dict(jaw_sync_stiffness_nm_rad=0.0, jaw_sync_damping_nms_rad=0.0)
            w = _rest_world(2e-3, 2.5e-4, **kw)
            w.act.valve_override = np.zeros(6)
            m = w.model
            qd = np.zeros(9)
            qd[7:9] = qd0
            m.set_state(m.crane_q(), qd, np.array([4.0, 0.0, DEFAULT_SPEC.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
            q = []
            for _ in range(150):
                assert m.advance(2e-3), m.solver_error
                q.append(m.crane_q()[7:9].copy())
            runs[sync, mode] = np.array(q)
    mean_sync, mean_free = runs[True, "common"].mean(axis=1), runs[False, "common"].mean(axis=1)
    excursion = np.ptp(mean_free)
    assert excursion > 1e-3  # the closed cylinder holds the common mode: a short oil-column swing
    assert np.abs(mean_sync - mean_free).max() < 0.02 * excursion
    gap_sync = runs[True, "differential"][:, 0] - runs[True, "differential"][:, 1]
    gap_free = runs[False, "differential"][:, 0] - runs[False, "differential"][:, 1]
    assert abs(gap_free[-1]) > 0.01 and abs(gap_sync[-1]) < 0.1 * abs(gap_free[-1])
