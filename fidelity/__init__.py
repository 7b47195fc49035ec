"""Low- and high-fidelity simulation of the trailer forwarder and the log-loading task.

One machine spec (:mod:`fidelity.spec`) generates the MuJoCo model (:mod:`fidelity.lowfi.mjcf`) and, later, the
Exudyn model; one task definition (:mod:`fidelity.task`) computes observation, reward and success for
every fidelity.
"""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported; headless machines (CI, GPU servers) need EGL, so choose
# it before anything in this package imports mujoco. Set MUJOCO_GL yourself (glfw, osmesa) to override.
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"] if _os.environ["MUJOCO_GL"] != "glfw" else "")
if not _os.environ["PYOPENGL_PLATFORM"]:
    del _os.environ["PYOPENGL_PLATFORM"]
