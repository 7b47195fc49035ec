"""Shared test settings: CPU only, headless rendering, quiet warp."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")
