"""The hydraulics of the batched mujoco-warp env: the hydraulic core's circuit step as Warp kernels (:mod:`.core`)
and the crane coupling around it (:mod:`.crane`: cylinder kinematics, the joint servo layer, the circuit sub-cycled
against a linearised joint response inside each MuJoCo step, static initialisation)."""
