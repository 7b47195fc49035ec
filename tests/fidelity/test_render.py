"""Offscreen rendering works headless (EGL/Mesa on CPU) and shows the scene."""

import numpy as np
import pytest

from fidelity.lowfi import mjcf
from fidelity.lowfi.render import render_qpos, write_video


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
