"""Actuation of the Exudyn forwarder: the joint servo layer and three interchangeable back-ends.

Back-ends (``ActuationConfig.backend``):

* ``ideal`` — stiff joint PD per active joint, τ = clip(kp·(g − q) + kv·(ġ − q̇), ±force_limit) with the spec's
  servo gains (:class:`fidelity.spec.ServoSpec`): isolates the effect of the hydraulics.
* ``hydraulic`` — the ``hydraulics`` model: slew and rotator motors, boom-lift, jib-tilt, telescope and
  grapple cylinders on ONE shared load-sensing pump (:class:`hydraulics.circuit.HydraulicCircuit`, stepped by the
  hydraulic core ``hydraulics/_core/core.c``).
* ``fmu`` — the hydraulics as FMUs. By default (no ``fmu_mapping`` / ``fmu_path``) the whole circuit is ONE
  co-simulation FMU, the reference circuit FMU (:class:`hydraulics.fmu.circuit.FmuCircuit`; the six functions on
  one load-sensing pump, built on demand with ``python -m fidelity.crane_fmu build-circuit``), set to the same
  parameters as ``hydraulic`` and filling the same outputs, the friction/end-stop linearization included, with
  the same kinematics and servo layer around its step (compiled: the two halves of ``fwd_actuation_step``,
  ``fwd_actuation_inputs`` / ``fwd_actuation_outputs``; reference: the Python methods). With a mapping
  (``fmu_mapping``: a machine mapping, or a single-FMU file = that FMU on every function of its kind; ``fmu_path``
  replaces a single-FMU file's FMU) the functions it names are FMU instances (:class:`hydraulics.fmu.FmuActuator`,
  cylinder or motor FMUs) and the others stay model actuators, all on the ONE load-sensing pump
  (:class:`hydraulics.fmu.plan.FmuPlan`, :class:`hydraulics.fmu.mixed.MixedCircuit`: flow sharing, load-sensing
  demand and energy of the FMU functions there). An FMU function without ``supply_flow`` and without a
  ``pump_power`` output leaves the back-end's energy not available (:attr:`HydraulicActuation.energy_available`).
  FMU functions give no slopes, so their end stops stay explicit (host-sized FMUs get the end stop softened to the
  coupling step, :func:`coupling_stable_end_stop`).

The circuit of every hydraulic back-end comes from :func:`hydraulics.crane_circuit.build_crane_circuit`; this module
adds the joint kinematics, the servo layer and the linearization of the actuator forces at the joints.

Closed-loop cylinder kinematics: the lift (pillar→boom) and tilt (boom→jib) cylinders are mounted at the spec's
pivot points. Each coupling step the bushing distance L(q), the stroke s = L − dead_length, the stroke rate
ṡ = (dL/dq)·q̇ and the moment arm dL/dq are computed from the joint angle (:class:`CylinderKinematics`), and the
cylinder force F becomes the joint torque τ = F·dL/dq — the virtual-work equivalent of the closed kinematic loop,
so the moment arm changes with the angle as on the real crane. Telescope: s = j4, τ = F. Grapple: one cylinder
between both jaw levers, s = lever·((j8 − j8_min) + (j9 − j9_min)), τ8 = τ9 = F·lever. Motors: position = joint
angle, the library applies the gear ratio (spec ``slew_drive`` / ``rotator_drive``).

Servo layer (a crane with joint sensors): per joint, the joint-position goal g (ramped linearly over the control
period, rate ġ) becomes a valve command

    u = clip((ġ + (g − q)/τ_servo) / q̇_max(q), −1, 1)

i.e. velocity feed-forward plus position feedback with time constant τ_servo, normalized by the joint speed the
actuator reaches at full opening at the current pose, q̇_max = (Q_rated/A)/|dL/dq| (A_A extending, A_B
retracting; motors Q_rated/(D·N)). Stroke-direction sign is taken from dL/dq, so u > 0 always extends.
"""

from __future__ import annotations

import ctypes
import math
import pathlib
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from fidelity.crane_drives import (
    FUNCTIONS,
    crane_actuator_configs,
    crane_model_circuit,
    crane_supply,
    full_opening_speeds,
)
from fidelity.exudyn._compiled import build
from fidelity.exudyn.model import EXUDYN_STEP_S
from fidelity.kinematics import CylinderKinematics, JointFrame
from fidelity.servo import (
    FEEDFORWARD_GAIN,
    JAW_SYNC_DAMPING_NMS_RAD,
    JAW_SYNC_STIFFNESS_NM_RAD,
    SERVO_TIME_CONSTANTS_S,
)
from fidelity.spec import (
    ACTIVE_JOINT_NAMES,
    DEFAULT_SPEC,
    JOINT_NAMES,
    ForwarderSpec,
)
from hydraulics.circuit import HydraulicCircuit
from hydraulics.components import (
    DEFAULT_SUBSTEP_S,
    stribeck_friction,
    stribeck_friction_slope,
)
from hydraulics.crane_circuit import CircuitRestartPoint, build_crane_circuit
from hydraulics.fmu import REFERENCE_MAPPING, FmuActuator, load_machine_mapping
from hydraulics.fmu.circuit import FmuCircuit
from hydraulics.fmu.mixed import MixedCircuit
from hydraulics.fmu.plan import FmuPlan, plan_fmu_functions, reference_circuit_fmu

BACKENDS = ("ideal", "hydraulic", "fmu")
ACTIVE_INDEX = tuple(JOINT_NAMES.index(n) for n in ACTIVE_JOINT_NAMES)  # active joints in the 9-vector


class ActuationError(ValueError):
    """An actuation configuration that cannot run (raised before any simulation)."""


@dataclass(frozen=True)
class ActuationConfig:
    """Which back-end drives the joints and how the servo layer turns goals into valve commands.

    servo_time_constant_s: position-feedback time constant τ_servo (s); feedforward_gain: K_ff on ġ;
    hydraulic_substep_s: the library's internal pressure sub-step (``max_substep_s``; backward Euler on the chambers'
    volume balance, L-stable; 0.25 ms, 8 per 2 ms coupling step: a 4× finer one changes no ringing frequency or
    damping ratio of benchmarks/exudyn_convergence.py by more than 1.2 %);
    fmu_mapping: a machine mapping (``[functions.<name>]``: the functions it names are FMUs, the others stay model
    actuators) or a single-FMU mapping (that FMU on every function of its kind, host-sized cylinders); default:
    none — the reference circuit FMU, or with ``fmu_path`` alone the reference ``hydraulic_cylinder.toml``;
    fmu_path: replaces the FMU of a single-FMU mapping (a machine mapping names each function's FMU). The reference
    FMUs are built on demand (``hydraulics.fmus.build``). An FMU is native code that you choose to run.
    rate_tolerance: the coupling's corrector (m/s at a cylinder, rad/s at a motor's joint): a step whose solved
    actuator rates miss the predicted ones the actuators moved at by more than this is solved once more, with the
    actuators evaluated again at the solved rates (the predictor misses at friction reversals and sticking, where
    the seal friction changes by 2·F_c within a few mm/s); ``inf``: never. Needs every FMU to save and restore its
    state (``canGetAndSetFMUstate``; else the world runs without the corrector).
    """

    backend: Literal["ideal", "hydraulic", "fmu"] = "hydraulic"
    servo_time_constant_s: float = 0.15
    # per function (FUNCTIONS order); None = all servo_time_constant_s (defaults: fidelity.servo)
    servo_time_constants_s: tuple[float, ...] | None = SERVO_TIME_CONSTANTS_S
    jaw_sync_stiffness_nm_rad: float = JAW_SYNC_STIFFNESS_NM_RAD  # grapple jaw synchronizing linkage (hydraulic)
    jaw_sync_damping_nms_rad: float = JAW_SYNC_DAMPING_NMS_RAD
    feedforward_gain: float = FEEDFORWARD_GAIN
    hydraulic_substep_s: float = DEFAULT_SUBSTEP_S
    # the Exudyn step = coupling step (sets the end-stop stability limits); ExudynSimConfig refuses one unlike
    # its model's step_s
    coupling_step_s: float = EXUDYN_STEP_S
    fmu_mapping: str | None = None
    fmu_path: str | None = None
    rate_tolerance: float = 3.0e-3

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ActuationError(f"unknown actuator back-end {self.backend!r}; choose one of {BACKENDS}")
        if not self.servo_time_constant_s > 0 or not self.hydraulic_substep_s > 0:
            raise ActuationError("servo_time_constant_s and hydraulic_substep_s must be > 0")
        if not self.rate_tolerance > 0:
            raise ActuationError(f"rate_tolerance must be > 0 (inf: no corrector), got {self.rate_tolerance!r}")
        tc = self.servo_time_constants_s
        if tc is not None and (len(tc) != len(FUNCTIONS) or min(tc) <= 0):
            raise ActuationError(f"servo_time_constants_s needs {len(FUNCTIONS)} values > 0 ({FUNCTIONS}), got {tc}")

    def time_constants_s(self) -> np.ndarray:
        """Servo time constant per active joint (7: j1 j2 j3 j4 j7 j8 j9), s."""
        tc = self.servo_time_constants_s or (self.servo_time_constant_s,) * len(FUNCTIONS)
        return np.array([tc[0], tc[1], tc[2], tc[3], tc[4], tc[5], tc[5]], dtype=float)


#: Minimal joint-side inertia seen by each function's end stop (kg·m² or kg, at the joint coordinate) and the
#: joint-per-actuator ratio² (arm² of the cylinder; grapple: 2·lever², both jaws): used to keep the explicitly
#: coupled end stops stable (slew: armature 2000 + crane; j2/j3 arms ≈ 0.3–0.7 m; telescope: extension + grapple
#: chain ≈ 150 kg, its 200 kg armature not counted; rotator: armature 20 + grapple/jaws; grapple: jaw 2.5 +
#: armature 20).
_STOP_INERTIA = {"slew": (3000.0, 1.0), "boom_lift": (3000.0, 0.5), "jib_tilt": (2000.0, 0.5),
                 "telescope": (150.0, 1.0), "rotator": (30.0, 1.0), "grapple": (22.5, 2 * 0.12 ** 2)}


def coupling_stable_end_stop(function: str, stop, step_s: float):
    """The library's end stop, softened where needed so that, applied explicitly once per coupling step h, it is
    stable: joint-side ω·h ≤ 0.3 (k·r²·h²/I ≤ 0.09) and c·r²·h/I ≤ 0.3 (r² = joint ratio², I = minimal inertia).
    Measured: the rotator's library stop (5e7 N·m/rad, 1e6 N·m·s/rad) exploded at h = 2 ms when a slewing log
    pushed j7 to 0."""
    inertia, ratio2 = _STOP_INERTIA[function]
    k_max = 0.09 * inertia / (ratio2 * step_s ** 2)
    c_max = 0.3 * inertia / (ratio2 * step_s)
    return replace(stop, stiffness=min(stop.stiffness, k_max), damping=min(stop.damping, c_max))


@dataclass
class ActuationOutput:
    """What one coupling step produced: joint forces (9, spec convention) and hydraulic readings per function.

    ``joint_stiffness`` / ``joint_damping`` (9, N·m/rad or N/m, N·m·s/rad or N·s/m, ≥ 0): the linearization of the
    friction and end-stop part of ``tau`` at the joint state (q + q̇·h, q̇) the actuators evaluated it at; the
    world applies τ + K·(q_ref − q) + D·(q̇_ref − q̇) inside the implicit solve (all zero: fully explicit)."""

    tau: np.ndarray
    pressure_a_pa: np.ndarray | None = None
    pressure_b_pa: np.ndarray | None = None
    pump_power_w: float = 0.0
    valve: np.ndarray | None = None
    joint_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(9))
    joint_damping: np.ndarray = field(default_factory=lambda: np.zeros(9))


class IdealActuation:
    """Stiff joint PD with the spec's servo gains and force limits."""

    backend = "ideal"

    def __init__(self, spec: ForwarderSpec = DEFAULT_SPEC) -> None:
        self.kp = np.array([s.kp for s in spec.servos])
        self.kv = np.array([s.kv for s in spec.servos])
        self.limit = np.array([s.force_limit for s in spec.servos])

    def reset(self, q: np.ndarray, gravity_tau: np.ndarray) -> None:
        """Nothing to initialize (the PD error builds up the holding torque)."""

    def pressures(self) -> np.ndarray:
        """(2, 6) chamber pressures A/B (Pa): zeros, the servos have no hydraulics."""
        return np.zeros((2, len(FUNCTIONS)))

    def step(self, goal: np.ndarray, goal_rate: np.ndarray, q: np.ndarray, qd: np.ndarray,
             dt: float) -> ActuationOutput:
        qa, qda = q[list(ACTIVE_INDEX)], qd[list(ACTIVE_INDEX)]
        tau = np.zeros(9)
        tau[list(ACTIVE_INDEX)] = np.clip(self.kp * (goal - qa) + self.kv * (goal_rate - qda), -self.limit, self.limit)
        return ActuationOutput(tau=tau)

    def get_state(self):
        return None

    def set_state(self, state) -> None:
        pass

    def close(self) -> None:
        pass


def uses_circuit_fmu(config: ActuationConfig) -> bool:
    """True when the ``fmu`` back-end runs the reference circuit FMU (no user cylinder FMU or mapping given)."""
    return config.backend == "fmu" and not config.fmu_mapping and not config.fmu_path


def check_actuation(config: ActuationConfig) -> FmuPlan | None:
    """Validate what ``config`` will run before any simulation: for the ``fmu`` back-end with a mapping, the mapping
    parses and every FMU validates (:func:`hydraulics.fmu.plan.plan_fmu_functions`). ``fmu_mapping`` (default: the
    reference ``hydraulic_cylinder.toml``) is read with :func:`hydraulics.fmu.load_machine_mapping`; ``fmu_path``
    replaces a single-FMU file's FMU. Returns the :class:`~hydraulics.fmu.plan.FmuPlan` (None for the other
    back-ends and the reference circuit FMU). Raises :class:`hydraulics.fmu.FmuError` or :class:`ActuationError`
    (one-line messages)."""
    if config.backend != "fmu" or uses_circuit_fmu(config):
        return None
    source = pathlib.Path(config.fmu_mapping) if config.fmu_mapping else REFERENCE_MAPPING
    machine = load_machine_mapping(source)
    if config.fmu_path and not machine.single_file:
        raise ActuationError(f"fmu_path (--fmu) replaces the FMU of a single-FMU mapping; {source} is a machine "
                             "mapping, whose functions name their FMUs")
    return plan_fmu_functions(machine, config.fmu_path)


class HydraulicActuation:
    """The six hydraulic functions of the crane (the hydraulics model or FMU cylinders) + the joint servo layer."""

    def __init__(self, spec: ForwarderSpec, frames: tuple[JointFrame, ...], config: ActuationConfig,
                 compiled: bool = True) -> None:
        """``compiled``: kinematics + servo layer in C around the core's circuit step in one call
        (``_compiled/hydraulics.c``; falls back to the Python kinematics and servo layer, with one warning, when the
        library cannot be built). False: the Python kinematics and servo layer. The hydraulic circuit is the core's
        step either way (:class:`hydraulics.circuit.HydraulicCircuit`)."""
        self.spec, self.cfg, self.backend = spec, config, config.backend
        self.supply = crane_supply(spec)
        cfgs = crane_actuator_configs(spec, config.hydraulic_substep_s)
        circuit_fmu = uses_circuit_fmu(config)
        #: the functions FMUs drive and how (None: the model circuit or the circuit FMU); validated here, before
        #: any FMU binary is loaded
        self.plan = check_actuation(config)
        if self.plan is not None:  # no slopes from FMUs: explicit end stops, softened where the host sizes them
            cfgs = {n: replace(c, end_stop=coupling_stable_end_stop(n, c.end_stop, config.coupling_step_s))
                    if n in self.plan.machine.functions else c for n, c in cfgs.items()}
        self.configs = cfgs
        self.lift = CylinderKinematics(frames, spec.lift_cylinder)
        self.tilt = CylinderKinematics(frames, spec.tilt_cylinder)
        self.lever = spec.grapple_drive.lever_m
        self.jaw_lower = np.array([spec.joint(n).lower for n in spec.grapple_drive.joints])
        self.i_jaws = [JOINT_NAMES.index(n) for n in spec.grapple_drive.joints]
        self.i = {n: JOINT_NAMES.index(j) for n, j in (("slew", spec.slew_drive.joint), ("boom_lift", "j2"),
                                                        ("jib_tilt", "j3"), ("telescope", "j4"),
                                                        ("rotator", spec.rotator_drive.joint))}
        if self.i["boom_lift"] != JOINT_NAMES.index(spec.lift_cylinder.joint) or \
                self.i["jib_tilt"] != JOINT_NAMES.index(spec.tilt_cylinder.joint):
            raise ActuationError("lift/tilt cylinders must drive j2/j3")
        # full-opening actuator speeds (no load): cylinders (ext, retr) m/s, motors rad/s at the joint
        self.speed_ext, self.speed_ret = full_opening_speeds(cfgs)
        self.stroke_max = np.array([getattr(cfgs[n], "stroke_m", math.inf) for n in FUNCTIONS])
        #: seal friction per function (coulomb, static, Stribeck velocity, tanh velocity, viscous; the core's
        #: friction law) and whether the host knows it (0: an FMU drives the function): the secant damping
        self.friction_table = np.array([[cfgs[n].friction.coulomb, cfgs[n].friction.static,
                                         cfgs[n].friction.stribeck_velocity, cfgs[n].friction.tanh_velocity,
                                         cfgs[n].friction.viscous] for n in FUNCTIONS], dtype=float)
        fmu_functions = self.plan.machine.functions if self.plan is not None else ()
        self.secant_mask = np.array([0.0 if n in fmu_functions else 1.0 for n in FUNCTIONS])
        #: every function's pump energy is known (False: an FMU function supplies itself without a pump_power)
        self.energy_available = self.plan is None or self.plan.energy_available
        self._tau_servo = config.time_constants_s()
        #: the six functions on the shared pump: the model circuit, the circuit FMU (the FMU holds the state), or
        #: the plan's FMU functions beside model functions
        self.circuit = build_crane_circuit(cfgs, self.supply, fmu_plan=self.plan,
                                           circuit_fmu=reference_circuit_fmu(crane_model_circuit(spec))
                                           if circuit_fmu else None)
        mixed = isinstance(self.circuit, MixedCircuit)
        #: the functions' actuators (the circuit FMU: none; it steps them all)
        self.actuators: list = [] if isinstance(self.circuit, FmuCircuit) else self.circuit.actuators
        #: function index → its FMU (fmu back-end with a mapping; the mixed circuit's)
        self.fmus: dict[int, FmuActuator] = self.circuit.fmus if mixed else {}
        #: the model functions beside FMUs, on the shared pump (the mixed circuit's ``model_circuit``); None where
        #: FMUs drive every function, or without a mapping (:attr:`circuit`: the whole model or the circuit FMU)
        self.model_circuit_beside_fmus: HydraulicCircuit | None = self.circuit.model_circuit if mixed else None
        self._restart_point = CircuitRestartPoint(self.circuit)
        #: the corrector can repeat a step: every FMU saves and restores its state
        self.can_restart = self._restart_point.can_restart
        self.compiled_step: _CompiledActuation | None = _compiled_actuation(self) if compiled else None
        self.max_pressure_pa = 0.0
        self._last: ActuationOutput | None = None
        #: (2, 6) chamber pressures A/B (Pa) of the static initialization (:meth:`reset`; zeros before the first)
        self._rest_pressures = np.zeros((2, len(FUNCTIONS)))
        #: the actuator lever arms and rates of the last step (the corrector's :meth:`rate_defect`)
        self._last_arm, self._last_vel = np.ones(6), np.zeros(6)
        self._saved_max_pressure_pa: float | None = None  # save_restart
        #: a compiled pre-step hook (fidelity.exudyn._compiled.coupling.CompiledPrestep) stepped the actuators
        #: last: :attr:`last` is built from the compiled output when read
        self.last_in_compiled_out = False
        self.valve_override: np.ndarray | None = None  # (6,) fixed valve commands (tests: closed valves, steps)

    @property
    def last(self) -> ActuationOutput | None:
        """What the last coupling step produced (None before the first step of an episode)."""
        if self.last_in_compiled_out:
            self._last = self.compiled_step.output()
            self.last_in_compiled_out = False
        return self._last

    @last.setter
    def last(self, value: ActuationOutput | None) -> None:
        self._last, self.last_in_compiled_out = value, False

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actuator positions (6), rates (6) and the Jacobian diagonal ∂position/∂q_joint (6; grapple: per jaw)."""
        pos, vel, arm = np.zeros(6), np.zeros(6), np.ones(6)
        i = self.i
        pos[0], vel[0] = q[i["slew"]], qd[i["slew"]]
        L2, a2 = self.lift.length(q[i["boom_lift"]])
        pos[1], vel[1], arm[1] = L2 - self.lift.mount.dead_length_m, a2 * qd[i["boom_lift"]], a2
        L3, a3 = self.tilt.length(q[i["jib_tilt"]])
        pos[2], vel[2], arm[2] = L3 - self.tilt.mount.dead_length_m, a3 * qd[i["jib_tilt"]], a3
        pos[3], vel[3] = q[i["telescope"]], qd[i["telescope"]]
        pos[4], vel[4] = q[i["rotator"]], qd[i["rotator"]]
        jq, jqd = q[self.i_jaws], qd[self.i_jaws]
        pos[5], vel[5], arm[5] = (self.lever * float((jq - self.jaw_lower).sum()), self.lever * float(jqd.sum()),
                                  self.lever)
        return pos, vel, arm

    def joint_linearization(self, position_slope: np.ndarray, velocity_slope: np.ndarray,
                            arm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint stiffness and damping (9 each, ≥ 0) of the actuators' friction + end stops from their slopes per
        function (6: dF/ds, dF/dṡ at the actuator coordinate): K = −arm²·dF/ds, D = −arm²·dF/dṡ, negative
        slopes (Stribeck drop) left explicit. Grapple: the cylinder's common mode moves both jaws (2·lever²)."""
        a2 = arm * arm
        a2[5] *= 2.0
        k = np.maximum(-a2 * position_slope, 0.0)
        d = np.maximum(-a2 * velocity_slope, 0.0)
        return self._to_joint(k, np.ones(6)), self._to_joint(d, np.ones(6))

    def friction_secant_slope(self, velocity_slope: np.ndarray, vel_start: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """The core's ``force_velocity_slope`` (6) with the seal friction's tangent at the rate ``vel`` it was
        evaluated at replaced by the secant between the start-of-step rate ``vel_start`` and ``vel`` (actuator
        coordinates), for the functions whose friction the host knows. The friction force stays the core's value
        at ``vel`` (the predicted end-of-step rate); the secant keeps the implicit damping of the steep stick
        region when that prediction overshoots through zero rate (a tangent far out on the flat Coulomb branch
        would leave the friction explicit and chatter). |Δv| ≤ 1e-9: the tangent."""
        out = np.array(velocity_slope, dtype=float)
        for k, name in enumerate(FUNCTIONS):
            dv = vel[k] - vel_start[k]
            if self.secant_mask[k] == 0.0 or abs(dv) <= 1e-9:
                continue
            fr = self.configs[name].friction
            secant = (stribeck_friction(vel[k], fr) - stribeck_friction(vel_start[k], fr)) / dv
            out[k] += stribeck_friction_slope(vel[k], fr) - secant
        return out

    def _to_joint(self, force: np.ndarray, arm: np.ndarray) -> np.ndarray:
        tau = np.zeros(9)
        i = self.i
        for k, n in enumerate(FUNCTIONS[:5]):
            tau[i[n]] = force[k] * arm[k]
        tau[self.i_jaws] = force[5] * arm[5]
        return tau

    # ------------------------------------------------------------------ static init
    def holding_loads(self, q: np.ndarray, gravity_tau: np.ndarray) -> np.ndarray:
        """Actuator loads (N / N·m) whose joint torques cancel the joint gravity torques ``gravity_tau`` (9)."""
        _, _, arm = self.kinematics(q, np.zeros(9))
        i = self.i
        loads = np.zeros(6)
        for k, n in enumerate(FUNCTIONS[:5]):
            loads[k] = -gravity_tau[i[n]] / arm[k]
        loads[5] = -float(gravity_tau[self.i_jaws].sum()) / (2.0 * arm[5])  # one cylinder, two levers: least squares
        return loads

    def reset(self, q: np.ndarray, gravity_tau: np.ndarray) -> None:
        """Closed valves and chamber pressures that hold the gravity load at pose q (static initialization)."""
        pos, _, _ = self.kinematics(q, np.zeros(9))
        pos = np.clip(pos, 0.0, self.stroke_max)
        loads = self.holding_loads(q, gravity_tau)
        if isinstance(self.circuit, MixedCircuit):  # FMU functions: exact equilibrium or settled against the load
            self.circuit.initialize_at_rest(loads, pos)
        else:
            self.circuit.reset(self.circuit.equilibrium_states(loads, pos))
        self._rest_pressures = self._circuit_pressures()
        self.max_pressure_pa = 0.0
        self.last = None  # no step of this episode yet (as after construction)

    def _circuit_pressures(self) -> np.ndarray:
        """(2, 6) chamber pressures A/B (Pa) of the circuit's current state, without stepping it: the model
        functions' states, the circuit FMU's state outputs, and a cylinder FMU's mapped ``pressure_a`` /
        ``pressure_b`` outputs (after its initialization or its last step; 0 where it maps none, as the mixed
        circuit's step reports)."""
        out = np.zeros((2, len(FUNCTIONS)))
        if isinstance(self.circuit, MixedCircuit):
            for k, a in enumerate(self.circuit.actuators):
                if k in self.fmus:
                    o = self.fmus[k].outputs
                    out[0, k], out[1, k] = o.get("pressure_a", 0.0), o.get("pressure_b", 0.0)
                else:
                    st = a.get_state()
                    out[0, k], out[1, k] = st.pressure_a_pa, st.pressure_b_pa
            return out
        for k, st in enumerate(self.circuit.get_state()):
            out[0, k], out[1, k] = st.pressure_a_pa, st.pressure_b_pa
        return out

    def pressures(self) -> np.ndarray:
        """(2, 6) chamber pressures A/B of the six functions (Pa, absolute): the last coupling step's, or — after
        :meth:`reset`, before the episode's first step — those of the static initialization (the closed-valve
        pressures that hold gravity, which the first step starts from)."""
        last = self.last
        if last is None or last.pressure_a_pa is None:
            return self._rest_pressures.copy()
        return np.stack([last.pressure_a_pa, last.pressure_b_pa])

    def reachable_joint_range(self, joint: str, n: int = 721) -> tuple[float, float]:
        """Joint interval in which the cylinder of ``joint`` (j2/j3) stays within its stroke (rad)."""
        kin, k = (self.lift, 1) if joint == "j2" else (self.tilt, 2)
        j = self.spec.joint(joint)
        qs = np.linspace(j.lower, j.upper, n)
        s = np.array([kin.stroke(x) for x in qs])
        ok = qs[(s >= 0.0) & (s <= self.stroke_max[k])]
        if len(ok) == 0:
            raise ActuationError(f"{joint}: the cylinder is outside its stroke over the whole joint range")
        return float(ok.min()), float(ok.max())

    def get_state(self) -> list:
        """Snapshot of the six functions' states (:meth:`hydraulics.circuit.HydraulicCircuit.get_state`)."""
        return self.circuit.get_state()

    def set_state(self, states: list) -> None:
        """Restore a snapshot from :meth:`get_state`."""
        self.circuit.set_state(states)

    # ------------------------------------------------------------------ servo + step
    def valve_commands(self, goal: np.ndarray, goal_rate: np.ndarray, q: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """Servo layer: joint goals (7 active) → valve commands (6 functions) in [−1, 1]."""
        ga, gra = np.asarray(goal), np.asarray(goal_rate)
        qa = q[list(ACTIVE_INDEX)]
        jrate = self.cfg.feedforward_gain * gra + (ga - qa) / self._tau_servo  # wanted joint rates (7)
        want = np.zeros(6)  # wanted actuator rates
        want[0], want[1], want[2], want[3], want[4] = (jrate[0], jrate[1] * arm[1], jrate[2] * arm[2], jrate[3],
                                                       jrate[4])
        want[5] = 0.5 * (jrate[5] + jrate[6]) * 2.0 * arm[5]
        speed = np.where(want >= 0.0, self.speed_ext, self.speed_ret)
        return np.clip(want / speed, -1.0, 1.0)

    def step(self, goal: np.ndarray, goal_rate: np.ndarray, q: np.ndarray, qd: np.ndarray, dt: float,
             qd_start: np.ndarray | None = None) -> ActuationOutput:
        """One coupling step of ``dt`` s: joint goals/rates (7) and joint values ``q`` (9) → joint forces and
        readings. ``qd`` (9): the joint rates the actuators move at and are linearized about (the world passes the
        predicted end-of-step rates); ``qd_start``: the rates at the start of the step: the actuators then start
        from q + (qd_start − qd)·dt/2, so that they end the step where the trapezoidal rule puts the joints
        (q + (qd_start + qd)·dt/2, the point the world's linearization pulls towards), and the friction's implicit
        damping is its secant from qd_start (:meth:`friction_secant_slope`); None: from q, the tangent. The servo
        layer reads ``q``."""
        if self.compiled_step is not None:
            self.last = self.compiled_step.step(goal, goal_rate, q, qd, dt, self.valve_override, qd_start)
            self.max_pressure_pa = max(self.max_pressure_pa, self.compiled_step.max_pressure_pa)
            return self.last
        if qd_start is None:
            pos, vel, arm = self.kinematics(q, qd)
            vel_start = vel
        else:  # start where moving at qd ends the step at the trapezoidal point q + (qd_start + qd)·dt/2
            q_eval = q + 0.5 * (qd_start - qd) * dt
            pos, vel, arm = self.kinematics(q_eval, qd)
            vel_start = self.kinematics(q_eval, qd_start)[1]
        self._last_arm, self._last_vel = arm, vel
        u = self.valve_commands(goal, goal_rate, q, arm) if self.valve_override is None else self.valve_override
        out = self.circuit.step(u, pos, vel, dt)
        force, pa, pb, power = out.force, out.pressure_a_pa, out.pressure_b_pa, out.pump_power_w
        stiffness, damping = self.joint_linearization(
            out.force_position_slope, self.friction_secant_slope(out.force_velocity_slope, vel_start, vel), arm)
        self.max_pressure_pa = max(self.max_pressure_pa, float(pa.max()), float(pb.max()))
        self.last = ActuationOutput(tau=self._to_joint(force, arm), pressure_a_pa=pa, pressure_b_pa=pb,
                                    pump_power_w=power, valve=u, joint_stiffness=stiffness, joint_damping=damping)
        return self.last

    # ------------------------------------------------------------------ the corrector's restart point
    def save_restart(self, core_states: bool = True) -> None:
        """Save the start of a step for :meth:`restart`: the circuit's restart point
        (:class:`hydraulics.crane_circuit.CircuitRestartPoint`: every FMU's state, the flow the shared-pump FMUs
        drew and, with ``core_states`` — False where the compiled hook saves them itself — the model actuators' core
        states) and the peak pressure."""
        self._restart_point.save(core_states)
        self._saved_max_pressure_pa = self.max_pressure_pa

    def restart(self) -> None:
        """Back to the last :meth:`save_restart`: the next :meth:`step` repeats that step."""
        if self._saved_max_pressure_pa is None:
            raise ActuationError("restart without save_restart")
        self.max_pressure_pa = self._saved_max_pressure_pa
        self._restart_point.restore()

    def rate_defect(self, qd: np.ndarray) -> float:
        """The largest miss of the solved joint rates ``qd`` (9) against the actuator rates the last step moved at,
        in units of :attr:`ActuationConfig.rate_tolerance` (the corrector's criterion; 0 with ``inf``)."""
        tol = self.cfg.rate_tolerance
        if not math.isfinite(tol):
            return 0.0
        i, arm, vel = self.i, self._last_arm, self._last_vel
        if self.compiled_step is not None:  # the compiled step keeps them in its struct
            arm, vel = np.array(self.compiled_step.s.arm_last), np.array(self.compiled_step.s.vel_last)
        solved = np.array([qd[i["slew"]], arm[1] * qd[i["boom_lift"]], arm[2] * qd[i["jib_tilt"]],
                           qd[i["telescope"]], qd[i["rotator"]], arm[5] * float(qd[self.i_jaws].sum())])
        return float(np.abs(solved - vel).max()) / tol

    def close(self) -> None:
        """Free the circuit's FMUs (nothing to free for the model circuit)."""
        if isinstance(self.circuit, (FmuCircuit, MixedCircuit)):
            self.circuit.close()


class _CompiledActuation:
    """Kinematics + servo layer + the core's circuit step of :class:`HydraulicActuation` in one compiled call
    (``fwd_actuation_step`` in ``fidelity/exudyn/_compiled/hydraulics.c``; the Python methods are the reference).
    The core advances the state blocks of the circuit's actuators in place, so ``get_state``/``set_state``/reset of
    the actuators and the Python path see the same state. :attr:`circuit_out` holds the core's outputs of the last
    step (``hydraulics._core.binding.layout()``: per function, then the pump totals).

    With the circuit FMU (:class:`hydraulics.fmu.circuit.FmuCircuit`) or FMU functions beside model functions
    (:class:`hydraulics.fmu.mixed.MixedCircuit`, a machine mapping) that circuit steps between the two compiled
    halves of the same call (``fwd_actuation_inputs`` writes the valve commands, positions and velocities into the
    circuit's input buffer, its ``advance`` steps, ``fwd_actuation_outputs`` reads its output buffer in the core's
    layout): the same arithmetic as the model circuit's path around the circuit's step."""

    def __init__(self, act: HydraulicActuation, lib) -> None:
        self.lib = lib
        #: the circuit stepped between the compiled halves (None: the model circuit, stepped inside the C call)
        self.fmu_circuit = act.circuit if isinstance(act.circuit, (FmuCircuit, MixedCircuit)) else None
        #: FMU functions beside model functions (their model actuators' core states are the caller's to restart)
        self.mixed = act.circuit if isinstance(act.circuit, MixedCircuit) else None

        def geom(k: CylinderKinematics) -> np.ndarray:
            ax = int(np.argmax(np.abs(k.frame.axis)))
            return np.ascontiguousarray(np.concatenate([
                np.asarray(k.frame.rotation, dtype=float).reshape(9), [ax, float(np.sign(k.frame.axis[ax]))],
                k.rod, k.offset - k.base, k.axis_parent]), dtype=float)

        self.buf = np.zeros((6, 9))  # goal, rate, q, qd (predicted end of step), valve override, qd at the start
        self.vel_start = np.zeros(6)
        self._keep = [geom(act.lift), geom(act.tilt), np.ascontiguousarray(act.jaw_lower, dtype=float),
                      np.ascontiguousarray(act._tau_servo, dtype=float), np.ascontiguousarray(act.speed_ext),
                      np.ascontiguousarray(act.speed_ret), self.buf[5], self.vel_start,
                      np.ascontiguousarray(act.friction_table), np.ascontiguousarray(act.secant_mask)]
        dp = build._dp
        lift, tilt, jl, ts, se, sr, qs, vs, fr, sec = (a.ctypes.data_as(dp) for a in self._keep)
        if self.fmu_circuit is None:
            self.core = core = act.circuit.core
            self.circuit_out = np.zeros_like(core.buffer)
            circuit, states = ctypes.pointer(core.struct), ctypes.addressof(core.state_pointers)
        else:  # the circuit FMU or the mixed circuit steps the circuit; its output buffer is in the core's layout
            self.core = None
            self.circuit_out = self.fmu_circuit.buffer
            circuit, states = None, None
            self.arm = np.zeros(6)  # the kinematics write u, position, velocity straight into the FMU's input rows
            self._uva = (*(r.ctypes.data for r in self.fmu_circuit.inputs), self.arm.ctypes.data)
            self._res = self.circuit_out.ctypes.data
        self.s = build.FwdActuation(circuit, states,
                                    self.circuit_out.ctypes.data_as(dp), lift, tilt, act.lift.mount.dead_length_m,
                                    act.tilt.mount.dead_length_m, act.lever, act.cfg.feedforward_gain, jl, ts, se, sr,
                                    qs, vs, fr, sec)
        self.out = np.zeros(53)
        b = self.buf
        self._p = (ctypes.byref(self.s), b[0].ctypes.data, b[1].ctypes.data, b[2].ctypes.data, b[3].ctypes.data,
                   self.out.ctypes.data)
        self._override = b[4].ctypes.data
        self.max_pressure_pa = 0.0

    def step(self, goal, goal_rate, q, qd, dt: float, valve_override=None, qd_start=None) -> ActuationOutput:
        """One coupling step of dt (s): joint goals (7), rates (7), q/qd (9; qd: the rates the actuators are
        linearized at), ``qd_start`` (9, the start-of-step rates; None: qd) → joint forces and readings
        (:meth:`HydraulicActuation.step`)."""
        b = self.buf
        b[0, :7], b[1, :7], b[2], b[3] = goal, goal_rate, q, qd
        b[5] = qd if qd_start is None else qd_start
        ov = None
        if valve_override is not None:
            b[4, :6] = valve_override
            ov = self._override
        s, pg, pr, pq, pqd, po = self._p
        self.run(pg, pr, pq, pqd, ov, dt, po)
        return self.output()

    def run(self, goal, goal_rate, q, qd, valve_override, dt: float, out) -> None:
        """The compiled step on raw pointers (addresses of float64 arrays: goal 7, rate 7, q 9, qd 9, valve
        override 6 or None, out 53 as :attr:`out`), the start-of-step rates in ``self.s.qd_start``. Raises
        :class:`ActuationError` when the core rejects the step, FmuError when an FMU fails."""
        s = self._p[0]
        if self.fmu_circuit is not None:  # the same C kinematics, servo layer and joint mapping around its step
            u, pos, vel, arm = self._uva
            self.lib.fwd_actuation_inputs(s, goal, goal_rate, q, qd, valve_override, dt, u, pos, vel, arm)
            self.fmu_circuit.advance(dt)  # FmuError on a failed FMU step
            self.lib.fwd_actuation_outputs(s, self._res, u, arm, vel, out)
        else:
            rc = self.lib.fwd_actuation_step(s, goal, goal_rate, q, qd, valve_override, dt, out)
            if rc:
                raise core_step_error(dt, rc)

    @property
    def circuit_in_c(self) -> bool:
        """The model circuit, stepped inside the compiled call (no FMU between the two halves)."""
        return self.fmu_circuit is None

    def output(self) -> ActuationOutput:
        """The last step's :class:`ActuationOutput` (copies of :attr:`out`); updates :attr:`max_pressure_pa`."""
        o = self.out
        self.max_pressure_pa = float(o[34])
        return ActuationOutput(tau=o[:9].copy(), pressure_a_pa=o[15:21].copy(), pressure_b_pa=o[21:27].copy(),
                               pump_power_w=float(o[27]), valve=o[28:34].copy(), joint_stiffness=o[35:44].copy(),
                               joint_damping=o[44:53].copy())


def core_step_error(dt: float, code: int) -> ActuationError:
    """The error for a step the hydraulic core rejected with ``code``."""
    return ActuationError(f"hydraulic core rejected the step at dt = {dt} s (code {code}: non-finite input or state)")


def _compiled_actuation(act: HydraulicActuation) -> _CompiledActuation | None:
    """The compiled actuation step, or None (the Python kinematics/servo path) when the C library cannot be built."""
    lib = build.load()
    return None if lib is None else _CompiledActuation(act, lib)


def make_actuation(spec: ForwarderSpec, frames: tuple[JointFrame, ...], config: ActuationConfig,
                   compiled: bool = True):
    """The back-end named by ``config.backend`` (validates the FMU mapping and every FMU here, before any
    simulation: :func:`check_actuation`)."""
    if config.backend == "ideal":
        return IdealActuation(spec)
    return HydraulicActuation(spec, frames, config, compiled)
