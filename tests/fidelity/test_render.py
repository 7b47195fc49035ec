"""Offscreen rendering works headless (EGL/Mesa on CPU) and shows the scene."""

import mujoco
import numpy as np
import pytest

from fidelity.lowfi import mjcf
from fidelity.lowfi.render import FollowCamera, burn_label, render_qpos, write_video


def test_render_a_frame_and_write_video(tmp_path):
    model = mjcf.build_model()
    qpos = np.tile(model.qpos0, (2, 1))
    try:
        frames = render_qpos(model, qpos, width=160, height=120)
    except RuntimeError as exc:  # no GL library at all: the error must say what to install
        pytest.fail(str(exc))
    assert len(frames) == 2 and frames[0].shape == (120, 160, 3)
    assert frames[0].std() > 10  # not a blank image: ground, trailer and crane are visible
    out = tmp_path / "ep.gif"
    write_video(frames, out, fps=5)
    assert out.stat().st_size > 1000


def test_follow_camera_tracks_the_grapple_and_the_log():
    """The free camera looks between the tool point and the log, closer when they are close, from outside the
    machine (its position lies farther from the pillar than the point it looks at)."""
    cam = mujoco.MjvCamera()
    follow = FollowCamera()
    pillar = np.zeros(3)
    tcp, log = np.array([0.0, -4.0, 1.0]), np.array([0.0, -4.0, 0.15])
    follow.update(cam, tcp, log, pillar)
    expected = follow.tcp_weight * tcp + (1 - follow.tcp_weight) * log
    np.testing.assert_allclose(cam.lookat, expected)
    near = cam.distance
    az, el = np.radians(cam.azimuth), np.radians(cam.elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    position = np.asarray(cam.lookat) - cam.distance * forward
    assert np.linalg.norm(position[:2]) > np.linalg.norm(expected[:2]) + 1.0 and position[2] > expected[2]
    far = FollowCamera()
    far.update(cam, np.array([0.0, -4.0, 4.0]), np.array([3.0, -6.0, 0.15]), pillar)
    assert follow.min_distance_m <= near < cam.distance <= far.max_distance_m
    # smoothing: one frame after a jump the view has moved a share `smoothing` of the way
    follow.update(cam, tcp + np.array([1.0, 0.0, 0.0]), log + np.array([1.0, 0.0, 0.0]), pillar)
    np.testing.assert_allclose(cam.lookat, expected + np.array([follow.smoothing, 0.0, 0.0]), atol=1e-9)


def test_label_is_burned_into_the_top_left_corner():
    frame = np.full((90, 160, 3), 100, np.uint8)
    out = burn_label(frame.copy(), "after, t = 1.0 s")
    changed = np.argwhere((out != 100).any(axis=2))
    assert changed.size and changed[:, 0].max() < 40 and changed[:, 1].min() == 0  # a box in the top-left corner
    assert out[:, :, 0].max() >= 200  # white glyphs on the darkened box
    assert (out[60:] == 100).all()  # the rest of the frame is untouched
