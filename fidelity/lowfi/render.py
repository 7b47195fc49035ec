"""Offscreen rendering of episodes with MuJoCo's renderer (EGL on GPU or Mesa on CPU, OSMesa as fallback).

``python -m fidelity.lowfi.render --out episode.mp4`` runs one oracle episode in C MuJoCo and writes a video (MP4, or
GIF by extension). :func:`render_qpos` renders any trajectory given in the MuJoCo model's qpos layout, e.g. a replay
recorded in the Exudyn model, so both fidelities are seen with the same geometry.

Camera ``follow`` (the default): a free camera that tracks the grapple's tool point and the log (looking at a point
between them, closer when they are close), from outside the machine and obliquely, so the jaws and the log stay in
view; it follows smoothly (first-order filter, :class:`FollowCamera`). Any camera of the model (``overview``) can be
named instead. A label (e.g. fidelity and phase) and the simulated time are burned into the top-left corner of every
frame (:func:`burn_label`, with matplotlib's bundled DejaVu Sans; no extra dependency).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
import torch
from matplotlib import font_manager, ft2font

from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import build_model
from fidelity.names import LOG_BODY, TCP_SITE
from fidelity.oracle import Oracle
from fidelity.task import TaskConfig
from infra import cli

FOLLOW = "follow"  # camera name of the grapple-following free camera


def _ensure_gl_backend() -> None:
    """Pick a headless OpenGL backend before mujoco creates a context (EGL first, then OSMesa)."""
    if "MUJOCO_GL" in os.environ:
        return
    os.environ["MUJOCO_GL"] = "egl"
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def make_renderer(model, width: int = 640, height: int = 360):
    """A ``mujoco.Renderer``; raises RuntimeError naming the missing system library if no GL backend works."""
    _ensure_gl_backend()

    try:
        return mujoco.Renderer(model, height, width)
    except Exception as exc:
        raise RuntimeError(
            f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}. Install EGL "
            "(apt-get install libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6) and set MUJOCO_GL=egl|osmesa."
        ) from exc


@dataclass
class FollowCamera:
    """Free camera following the grapple's tool point (TCP) and the log.

    Looks at ``tcp_weight`` · TCP + (1 − ``tcp_weight``) · log centre, from ``distance_m`` =
    clip(``base_distance_m`` + ``spread_gain`` · |TCP − log|, ``min_distance_m``, ``max_distance_m``) away; the
    horizontal view direction points back at the crane pillar from outside, turned by ``azimuth_offset_deg``, and
    the view is ``elevation_deg`` below the horizon (degrees). Each frame moves the view a share ``smoothing`` of the
    way to its target (a first-order filter per frame); the first frame starts on target.
    """

    tcp_weight: float = 0.6
    base_distance_m: float = 4.5
    spread_gain: float = 0.8
    min_distance_m: float = 4.0
    max_distance_m: float = 10.0
    azimuth_offset_deg: float = 50.0
    elevation_deg: float = -35.0
    smoothing: float = 0.2

    def __post_init__(self) -> None:
        self._state: np.ndarray | None = None  # lookat x, y, z (m), distance (m), azimuth (deg, unwrapped)

    def target(self, tcp_m: np.ndarray, log_m: np.ndarray, pillar_m: np.ndarray) -> np.ndarray:
        lookat = self.tcp_weight * tcp_m + (1.0 - self.tcp_weight) * log_m
        spread_m = float(np.linalg.norm(tcp_m - log_m))
        distance_m = min(max(self.base_distance_m + self.spread_gain * spread_m, self.min_distance_m),
                         self.max_distance_m)
        radial = lookat[:2] - pillar_m[:2]
        outward_deg = math.degrees(math.atan2(radial[1], radial[0])) if np.linalg.norm(radial) > 0.3 else 0.0
        azimuth_deg = outward_deg + 180.0 + self.azimuth_offset_deg  # view direction: from outside, at the pillar
        return np.array([*lookat, distance_m, azimuth_deg])

    def update(self, cam: mujoco.MjvCamera, tcp_m: np.ndarray, log_m: np.ndarray, pillar_m: np.ndarray) -> None:
        goal = self.target(tcp_m, log_m, pillar_m)
        if self._state is None:
            self._state = goal
        else:
            goal[4] = self._state[4] + (goal[4] - self._state[4] + 180.0) % 360.0 - 180.0  # shortest turn
            self._state = self._state + self.smoothing * (goal - self._state)
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self._state[:3]
        cam.distance = float(self._state[3])
        cam.azimuth = float(self._state[4])
        cam.elevation = self.elevation_deg


_FONT_PATH = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans"))


def burn_label(frame: np.ndarray, text: str, size_px: int = 14) -> np.ndarray:
    """Draw ``text`` (white on a dark box) into the top-left corner of an (H, W, 3) uint8 frame, in place."""
    font = ft2font.FT2Font(_FONT_PATH)
    font.set_size(size_px * 0.75, 96)  # points at 96 dpi → pixels
    font.set_text(text, 0.0)
    font.draw_glyphs_to_bitmap(antialiased=True)
    glyphs = np.asarray(font.get_image(), dtype=np.float32) / 255.0
    pad = 4
    h = min(glyphs.shape[0], frame.shape[0] - 2 * pad)
    w = min(glyphs.shape[1], frame.shape[1] - 2 * pad)
    box = frame[: h + 2 * pad, : w + 2 * pad].astype(np.float32)
    box *= 0.4  # darkened backdrop
    alpha = glyphs[:h, :w, None]
    box[pad: pad + h, pad: pad + w] = box[pad: pad + h, pad: pad + w] * (1.0 - alpha) + 255.0 * alpha
    frame[: h + 2 * pad, : w + 2 * pad] = box.astype(np.uint8)
    return frame


def render_qpos(model, qpos: np.ndarray, width: int = 640, height: int = 360, camera: str = FOLLOW,
                every: int = 1, label: str | None = None, dt_s: float | None = None,
                follow: FollowCamera | None = None, shadows: bool = False, msaa_samples: int = 0,
                on_frame: Callable[[], None] | None = None) -> list[np.ndarray]:
    """Render frames (H, W, 3 uint8) of a qpos trajectory (T, nq) of the generated forwarder model.

    ``camera``: :data:`FOLLOW` (the grapple-following :class:`FollowCamera`, settings ``follow``) or the name of a
    camera of the model. ``label``: text burned into every frame; with ``dt_s`` (s between qpos rows) the simulated
    time ``t = … s`` is appended. ``shadows`` and ``msaa_samples`` (multisample anti-aliasing) are off by default:
    with Mesa's software renderer they dominate the frame time. ``follow`` keeps its filter state between calls.
    ``on_frame`` is called after every rendered frame (progress bars).
    """
    samples = model.vis.quality.offsamples
    model.vis.quality.offsamples = msaa_samples  # read when the renderer's framebuffer is made
    try:
        renderer = make_renderer(model, width, height)
    finally:
        model.vis.quality.offsamples = samples
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    tracker = follow or FollowCamera()
    tcp_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE)
    log_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, LOG_BODY)
    pillar_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pillar")
    frames = []
    for i in range(0, len(qpos), every):
        data.qpos[:] = qpos[i]
        mujoco.mj_forward(model, data)
        if camera == FOLLOW:
            tracker.update(cam, data.site_xpos[tcp_id], data.xpos[log_id], data.xpos[pillar_id])
            renderer.update_scene(data, camera=cam)
        else:
            renderer.update_scene(data, camera=camera)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        frame = renderer.render().copy()
        if label is not None or dt_s is not None:
            parts = [label] if label else []
            if dt_s is not None:
                parts.append(f"t = {i * dt_s:5.1f} s")
            burn_label(frame, "   ".join(parts))
        frames.append(frame)
        if on_frame is not None:
            on_frame()
    renderer.close()
    return frames


def write_video(frames: list[np.ndarray], path: Path, fps: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps, macro_block_size=8)


def record_oracle_episode(seed: int = 0) -> tuple[object, np.ndarray]:
    """Run one oracle episode on the C-MuJoCo backend; return (MjModel, qpos trajectory (T, nq))."""
    env = make_env(1, backend="mjc", seed=seed)
    oracle = Oracle(1, "cpu", env.spec, env.cfg.control_dt_s)
    oracle.reset(torch.ones(1, dtype=torch.bool))
    traj = [env.sim.qpos()[0].numpy().astype(np.float64)]
    for _ in range(env.max_episode_length - 1):
        env.step(oracle.act(env.sim.state()))
        traj.append(env.sim.qpos()[0].numpy().astype(np.float64))
    return env.sim.mj_model, np.stack(traj)


def main(argv: list[str] | None = None) -> None:
    parser = cli.ArgumentParser(prog="python -m fidelity.lowfi.render",
                                description="Render an episode of the forwarder to MP4/GIF.")
    parser.add_argument("--out", type=Path, default=Path("out") / "episode.mp4", help="video file (.mp4 or .gif)")
    parser.add_argument("--seed", type=cli.nonnegative_int, default=0, help="episode seed of the oracle run")
    parser.add_argument("--replay", type=Path, default=None,
                        help="render a recorded qpos trajectory (.npz with key 'qpos') instead of an oracle run")
    parser.add_argument("--width", type=cli.positive_int, default=640, help="frame width (px)")
    parser.add_argument("--height", type=cli.positive_int, default=360, help="frame height (px)")
    parser.add_argument("--every", type=cli.positive_int, default=1, help="render every n-th control step")
    parser.add_argument("--camera", default=FOLLOW,
                        help=f"{FOLLOW} (tracks the grapple and the log) or a camera of the model, e.g. overview")
    parser.add_argument("--label", default=None, help="text burned into every frame (the simulated time follows)")
    cli.add_verbose(parser)
    args = parser.parse_args(argv)
    with cli.refusing():
        cli.refuse_unwritable_file(args.out, "--out")
        if args.replay is not None and not args.replay.is_file():
            raise cli.CliError(f"--replay {args.replay} does not exist")
    if args.replay is not None:
        qpos = np.load(args.replay)["qpos"]
        model = build_model()
        if qpos.ndim != 2 or qpos.shape[1] != model.nq:
            cli.fail(f"--replay qpos must have shape (T, {model.nq}), got {qpos.shape}")
    else:
        model, qpos = record_oracle_episode(args.seed)
    label = args.label if args.label is not None else ("replay" if args.replay else "MuJoCo, scripted oracle")
    dt_s = TaskConfig().control_dt_s  # the recorded rows are control steps
    frames = render_qpos(model, qpos, args.width, args.height, camera=args.camera, every=args.every, label=label,
                         dt_s=dt_s)
    fps = 1.0 / (dt_s * args.every)
    write_video(frames, args.out, fps)
    print(f"wrote {args.out}: {len(frames)} frames at {fps:.1f} fps")


if __name__ == "__main__":
    main()
