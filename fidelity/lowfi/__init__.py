"""The low-fidelity model: spec → MJCF (:mod:`.mjcf`), batched mujoco-warp (:mod:`.mjwarp`) and C-MuJoCo (:mod:`.mjc`)
backends, the env factory (:func:`fidelity.lowfi.env.make_env`) and the offscreen renderer (:mod:`.render`)."""
