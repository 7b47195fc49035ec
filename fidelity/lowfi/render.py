"""Offscreen rendering of episodes with MuJoCo's renderer (EGL on GPU or Mesa on CPU, OSMesa as fallback).

``python -m fidelity.lowfi.render --out episode.mp4`` runs one oracle episode in C MuJoCo and writes a video (MP4, or GIF
by extension). :func:`render_qpos` renders any trajectory given in the MuJoCo model's qpos layout, e.g. a replay
recorded in the Exudyn model, so both fidelities are seen with the same geometry.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
import torch

from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import build_model
from fidelity.oracle import Oracle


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
    except Exception as exc:  # noqa: BLE001 - report which backend failed and how to fix it
        raise RuntimeError(
            f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}. Install EGL "
            "(apt-get install libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6) and set MUJOCO_GL=egl|osmesa."
        ) from exc


def render_qpos(model, qpos: np.ndarray, width: int = 640, height: int = 360, camera: str = "overview",
                every: int = 1) -> list[np.ndarray]:
    """Render frames (H, W, 3 uint8) of a qpos trajectory (T, nq) of the generated forwarder model."""
    renderer = make_renderer(model, width, height)
    data = mujoco.MjData(model)
    frames = []
    for q in qpos[::every]:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=camera)
        frames.append(renderer.render().copy())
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
    parser = argparse.ArgumentParser(description="Render an episode of the forwarder to MP4/GIF.")
    parser.add_argument("--out", type=Path, default=Path("episode.mp4"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replay", type=Path, default=None,
                        help="render a recorded qpos trajectory (.npz with key 'qpos') instead of an oracle run")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--every", type=int, default=1, help="render every n-th control step")
    args = parser.parse_args(argv)
    if args.replay is not None:
        if not args.replay.is_file():
            sys.exit(f"replay file {args.replay} does not exist")
        qpos = np.load(args.replay)["qpos"]
        model = build_model()
        if qpos.ndim != 2 or qpos.shape[1] != model.nq:
            sys.exit(f"replay qpos must have shape (T, {model.nq}), got {qpos.shape}")
    else:
        model, qpos = record_oracle_episode(args.seed)
    frames = render_qpos(model, qpos, args.width, args.height, every=args.every)
    fps = 1.0 / (0.09 * args.every)
    write_video(frames, args.out, fps)
    print(f"wrote {args.out}: {len(frames)} frames at {fps:.1f} fps")


if __name__ == "__main__":
    main()
