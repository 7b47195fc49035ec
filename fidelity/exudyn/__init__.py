"""The high-fidelity Exudyn model of the forwarder: multibody tree (:mod:`.model`), penalty contact (:mod:`.contact`),
actuation back-ends (:mod:`.actuation`: ideal servos, the hydraulic model, FMUs), worlds and worker processes
(:mod:`.sim`), the rsl-rl vector env and CLI (:mod:`.env`, ``python -m fidelity.exudyn``); the per-step hot path in C
(:mod:`._compiled`). Masses and inertias come from the compiled MuJoCo model of the same spec
(:func:`fidelity.lowfi.mjcf.build_model`): spec → MJCF → both simulators."""
