"""The high-fidelity Exudyn model of the forwarder: multibody tree (:mod:`.model`), penalty contact (:mod:`.contact`),
actuation back-ends (:mod:`.actuation`: ideal servos, the hydraulic model, FMUs), worlds and worker processes
(:mod:`.sim`), the rsl-rl vector env and CLI (:mod:`.env`, ``python -m fidelity.exudyn``); the per-step hot path in C
(:mod:`._compiled`). The Exudyn model is built from the machine spec (:mod:`fidelity.spec`), as the MJCF is; the one
import from the low-fidelity side is the compiled MuJoCo model of the same spec
(:func:`fidelity.lowfi.mjcf.build_model`), whose body/qpos layout (:class:`fidelity.backend.ModelIndex`) the shared
env and the replay read."""
