"""The actuator interface and the model actuators (valve-controlled cylinder and motor on the hydraulic core).

Co-simulation contract (explicit coupling, one call per multibody step)::

    out = actuator.step(u, position, velocity, dt)      # u ∈ [−1, 1]
    apply out.force  (N along +stroke, or N·m about the joint axis)

Positive u opens P→A (extends a cylinder / turns a motor in +angle).
The position is the stroke s ∈ [0, L] (m) for cylinders and the joint angle
(rad) for motors; velocity is its time derivative.  The physics is the C core
(:mod:`hydraulics._core`): a model actuator is a circuit of one function on its
own pump (``supply.max_flow_m3_s`` limits its flow), and its state lives in the
core's state block (:attr:`_ModelActuatorBase.core_state`), which a
:class:`~hydraulics.circuit.HydraulicCircuit` steps in place.
"""

from __future__ import annotations

import abc
import math
import operator
from dataclasses import dataclass

import numpy as np

from ._core.binding import CircuitCore, function_row, layout, new_state
from .components import (
    CylinderConfig,
    EndStopConfig,
    FluidConfig,
    FrictionConfig,
    MotorConfig,
    SupplyConfig,
    ValveConfig,
)

__all__ = [
    "ActuatorState",
    "ActuatorOutput",
    "HydraulicActuator",
    "ModelCylinderActuator",
    "ModelMotorActuator",
    "DEFAULT_BACK_PRESSURE_PA",
]

#: Pressure kept in the non-loaded chamber by ``equilibrium_state`` (Pa): the
#: residual pressure trapped between the closed spool / load-holding valve and
#: the piston (LUT examples start at 2–8 MPa; 1 MPa is a mild holding pressure).
DEFAULT_BACK_PRESSURE_PA = 1.0e6


@dataclass(frozen=True)
class ActuatorState:
    """Complete internal state (enough for exact save/restore)."""

    pressure_a_pa: float
    pressure_b_pa: float
    spool_position: float = 0.0
    spool_velocity_1_s: float = 0.0
    time_s: float = 0.0
    predicted_position: float = math.nan  # actuator coordinate the last step assumed at its end (NaN: none yet)

    def __post_init__(self) -> None:
        for name in ("pressure_a_pa", "pressure_b_pa", "spool_position", "spool_velocity_1_s", "time_s"):
            val = getattr(self, name)
            if not math.isfinite(val):
                raise ValueError(f"ActuatorState.{name} must be finite, got {val!r}")
        if self.pressure_a_pa <= 0.0 or self.pressure_b_pa <= 0.0:
            raise ValueError("ActuatorState pressures are absolute and must be > 0 Pa, got "
                             f"p_A={self.pressure_a_pa!r}, p_B={self.pressure_b_pa!r}")


@dataclass(frozen=True)
class ActuatorOutput:
    """Result of one step.  ``force`` is N (cylinder, along +stroke) or N·m
    (motor, about the joint axis); energies are integrated over the step (J).

    ``pump_power_w``/``pump_energy_j`` are None where the actuator gives no energy (an FMU that maps neither
    a pump power nor a supply flow); ``supply_flow_m3_s`` is the flow an FMU draws from its supply port, where it
    maps one (None otherwise)."""

    force: float
    pressure_a_pa: float
    pressure_b_pa: float
    flow_a_m3_s: float
    flow_b_m3_s: float
    pump_pressure_pa: float
    pump_flow_m3_s: float
    pump_power_w: float | None
    friction: float
    end_stop: float
    spool_position: float
    valve_opening: float
    flow_scale: float
    pump_energy_j: float | None
    throttling_loss_j: float
    leakage_loss_j: float
    hydraulic_work_j: float
    compression_energy_j: float
    time_s: float
    required_supply_pa: float
    rotary: bool = False
    supply_flow_m3_s: float | None = None

    @property
    def energy_available(self) -> bool:
        """The step carries a pump power (and energy)."""
        return self.pump_power_w is not None

    @property
    def force_n(self) -> float:
        """Rod force in N (cylinders only)."""
        if self.rotary:
            raise AttributeError("this is a rotary actuator: use torque_n_m")
        return self.force

    @property
    def torque_n_m(self) -> float:
        """Joint torque in N·m (motors only)."""
        if not self.rotary:
            raise AttributeError("this is a linear actuator: use force_n")
        return self.force


def _check_inputs(u: float, position: float, velocity: float, dt: float) -> None:
    if not (isinstance(u, (int, float)) and math.isfinite(u)) or abs(u) > 1.0 + 1e-9:
        raise ValueError(f"valve command u must be a finite number in [-1, 1], got {u!r}")
    if not math.isfinite(position):
        raise ValueError(f"position must be finite, got {position!r}")
    if not math.isfinite(velocity):
        raise ValueError(f"velocity must be finite, got {velocity!r}")
    if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
        raise ValueError(f"time step dt must be in (0, 1] s, got {dt!r}")


class HydraulicActuator(abc.ABC):
    """Abstract actuator: valve command + kinematics in, force/torque out."""

    rotary: bool = False

    @abc.abstractmethod
    def step(self, u: float, position: float, velocity: float, dt: float) -> ActuatorOutput:
        """Advance dt seconds with command u, position (m|rad), velocity (m/s|rad/s)."""

    @abc.abstractmethod
    def reset(self, state: ActuatorState | None = None) -> None:
        """Reset to ``state`` (default: equilibrium with zero load, valve closed)."""

    @abc.abstractmethod
    def get_state(self) -> ActuatorState:
        """Snapshot of the internal state."""

    @abc.abstractmethod
    def set_state(self, state: ActuatorState) -> None:
        """Restore a snapshot from :meth:`get_state`."""

    @abc.abstractmethod
    def equilibrium_state(self, load: float, position: float,
                          back_pressure_pa: float = DEFAULT_BACK_PRESSURE_PA) -> ActuatorState:
        """Closed-valve state whose pressures produce ``load`` (N or N·m) at rest."""


def _common_fields(valve: ValveConfig, fluid: FluidConfig, friction: FrictionConfig, stop: EndStopConfig,
                   max_substep_s: float, newton_iterations: int) -> dict[str, float]:
    return dict(
        oil_bulk_modulus_pa=fluid.oil_bulk_modulus_pa, wall_bulk_modulus_pa=fluid.cylinder_bulk_modulus_pa,
        hose_bulk_modulus_pa=fluid.hose_bulk_modulus_pa, cavitation_floor_pa=fluid.cavitation_floor_pa,
        cavitation_transition_pa=fluid.cavitation_transition_pa, min_modulus_fraction=fluid.min_modulus_fraction,
        meter_in_coefficient=valve.meter_in_coefficient, meter_out_coefficient=valve.meter_out_coefficient,
        laminar_transition_pa=valve.laminar_transition_pa, deadband=valve.deadband,
        spool_omega_rad_s=2.0 * math.pi * valve.spool_bandwidth_hz, spool_damping=valve.spool_damping,
        friction_coulomb=friction.coulomb, friction_static=friction.static,
        friction_stribeck_velocity=friction.stribeck_velocity, friction_tanh_velocity=friction.tanh_velocity,
        friction_viscous=friction.viscous, stop_stiffness=stop.stiffness, stop_damping=stop.damping,
        stop_cushion_length=stop.cushion_length, max_substep_s=max_substep_s,
        newton_iterations=float(newton_iterations))


def cylinder_core_parameters(cfg: CylinderConfig) -> np.ndarray:
    """The core's parameter row of a cylinder: V_A = V_hA + A_A·s, V_B = V_hB + A_B·(L − s), stops at 0 and L."""
    ks = cfg.valve.spool_leakage_m3_s_pa
    return function_row(
        rotary=0.0, area_a=cfg.area_a_m2, area_b=cfg.area_b_m2, hose_volume_a_m3=cfg.hose_volume_a_m3,
        hose_volume_b_m3=cfg.hose_volume_b_m3, body_volume_a0_m3=0.0, body_volume_a_slope=cfg.area_a_m2,
        body_volume_b0_m3=cfg.area_b_m2 * cfg.stroke_m, body_volume_b_slope=-cfg.area_b_m2, gear_ratio=1.0,
        spool_leakage_a_m3_s_pa=0.0 if cfg.load_holding_a else ks,
        spool_leakage_b_m3_s_pa=0.0 if cfg.load_holding_b else ks,
        internal_leakage_m3_s_pa=cfg.internal_leakage_m3_s_pa, motor_loss_fraction=0.0,
        motor_loss_tanh_speed_rad_s=1.0, stop_lower=0.0, stop_upper=cfg.stroke_m,
        **_common_fields(cfg.valve, cfg.fluid, cfg.friction, cfg.end_stop, cfg.max_substep_s, cfg.newton_iterations))


def motor_core_parameters(cfg: MotorConfig) -> np.ndarray:
    """The core's parameter row of a motor: a_A = a_B = D, constant volumes V_h + V_motor/2, gear N."""
    ks = cfg.valve.spool_leakage_m3_s_pa
    half = 0.5 * cfg.motor_volume_m3
    return function_row(
        rotary=1.0, area_a=cfg.displacement_m3_rad, area_b=cfg.displacement_m3_rad,
        hose_volume_a_m3=cfg.hose_volume_a_m3, hose_volume_b_m3=cfg.hose_volume_b_m3, body_volume_a0_m3=half,
        body_volume_a_slope=0.0, body_volume_b0_m3=half, body_volume_b_slope=0.0, gear_ratio=cfg.gear_ratio,
        spool_leakage_a_m3_s_pa=0.0 if cfg.load_holding_a else ks,
        spool_leakage_b_m3_s_pa=0.0 if cfg.load_holding_b else ks, internal_leakage_m3_s_pa=cfg.leakage_m3_s_pa,
        motor_loss_fraction=1.0 - cfg.mechanical_efficiency, motor_loss_tanh_speed_rad_s=cfg.loss_tanh_speed_rad_s,
        stop_lower=cfg.angle_min_rad, stop_upper=cfg.angle_max_rad,
        **_common_fields(cfg.valve, cfg.fluid, cfg.friction, cfg.end_stop, cfg.max_substep_s, cfg.newton_iterations))


#: the core's state block, in ActuatorState's field order
_STATE_FIELDS = ("pressure_a_pa", "pressure_b_pa", "spool_position", "spool_velocity_1_s", "time_s",
                 "predicted_position")
_TIME = _STATE_FIELDS.index("time_s")
_OUTPUT_FIELDS = ("force", "pressure_a_pa", "pressure_b_pa", "flow_a_m3_s", "flow_b_m3_s", "meter_in_flow_m3_s",
                  "friction", "end_stop", "spool_position", "valve_opening", "pump_energy_j", "throttling_loss_j",
                  "leakage_loss_j", "hydraulic_work_j", "compression_energy_j", "required_supply_pa")
_columns: tuple[operator.itemgetter, int, int] | None = None


def _output_columns() -> tuple[operator.itemgetter, int, int]:
    """Getter of :data:`_OUTPUT_FIELDS` from the core's output row, and the columns of the pump pressure and flow
    scale in its totals (read once from the library's layout)."""
    global _columns
    if _columns is None:
        lay = layout()
        _columns = (operator.itemgetter(*(lay.output.index(n) for n in _OUTPUT_FIELDS)),
                    lay.total.index("pump_pressure_pa"), lay.total.index("flow_scale"))
    return _columns


def actuator_output(out_row: np.ndarray, totals: np.ndarray, rotary: bool, dt: float, time_s: float) -> ActuatorOutput:
    """:class:`ActuatorOutput` of one function from the core's output row and circuit totals (pump pressure and
    flow scale of the circuit; pump flow, energy and power: this function's share)."""
    pick, i_pump, i_scale = _output_columns()
    (force, pa, pb, qa, qb, q_in, fric, stop, xv, x, e_pump, e_thr, e_leak, w_hyd, e_comp, req) = pick(out_row.tolist())
    return ActuatorOutput(
        force=force, pressure_a_pa=pa, pressure_b_pa=pb, flow_a_m3_s=qa, flow_b_m3_s=qb,
        pump_pressure_pa=float(totals[i_pump]), pump_flow_m3_s=q_in, pump_power_w=e_pump / dt, friction=fric,
        end_stop=stop, spool_position=xv, valve_opening=x, flow_scale=float(totals[i_scale]), pump_energy_j=e_pump,
        throttling_loss_j=e_thr, leakage_loss_j=e_leak, hydraulic_work_j=w_hyd, compression_energy_j=e_comp,
        time_s=time_s, required_supply_pa=req, rotary=rotary)


class _ModelActuatorBase(HydraulicActuator):
    """Shared logic of the model actuators: one function of the core on its own pump.

    ``core_parameters`` (the core's parameter row) and ``core_state`` (the state block p_A, p_B, x_v, ẋ_v, t,
    predicted position the core advances in place) are what a :class:`~hydraulics.circuit.HydraulicCircuit` steps;
    change the state through :meth:`set_state` / :meth:`reset`."""

    def __init__(self, parameters: np.ndarray, supply: SupplyConfig) -> None:
        if layout().state != _STATE_FIELDS:
            raise RuntimeError(f"hydraulic core state layout {layout().state} is not ActuatorState's {_STATE_FIELDS}")
        self.supply = supply
        self.core_parameters = parameters
        self.core_parameters.setflags(write=False)
        self.core_state = new_state(supply.tank_pressure_pa, supply.tank_pressure_pa)
        self._core = CircuitCore(parameters[None, :], supply.tank_pressure_pa, supply.relief_pressure_pa,
                                 supply.margin_pressure_pa, supply.max_flow_m3_s, [self.core_state])

    # -- state --------------------------------------------------------------
    def get_state(self) -> ActuatorState:
        return ActuatorState(*self.core_state.tolist())

    def set_state(self, state: ActuatorState) -> None:
        if not isinstance(state, ActuatorState):
            raise TypeError(f"state must be an ActuatorState, got {type(state).__name__}")
        self.core_state[:] = (state.pressure_a_pa, state.pressure_b_pa, state.spool_position,
                              state.spool_velocity_1_s, state.time_s, state.predicted_position)

    def reset(self, state: ActuatorState | None = None) -> None:
        if state is None:
            state = self.equilibrium_state(0.0, self._default_position())
        self.set_state(state)

    @abc.abstractmethod
    def _default_position(self) -> float: ...

    # -- stepping -----------------------------------------------------------
    def step(self, u: float, position: float, velocity: float, dt: float) -> ActuatorOutput:
        """Advance one step of ``dt`` s on the actuator's own pump (flow limited to ``supply.max_flow_m3_s``)."""
        _check_inputs(u, position, velocity, dt)
        core = self._core
        inp = core.inputs
        inp[0, 0], inp[1, 0], inp[2, 0] = u, position, velocity
        core.step(dt)
        return actuator_output(core.out[0], core.totals, self.rotary, dt, float(self.core_state[_TIME]))

    def _check_equilibrium(self, pa: float, pb: float, load: float) -> ActuatorState:
        limit = self.supply.relief_pressure_pa
        if max(pa, pb) > limit:
            raise ValueError(f"load {load!r} needs a chamber pressure of {max(pa, pb):.4g} Pa, above the relief "
                             f"setting {limit:.4g} Pa: the actuator cannot hold it")
        return ActuatorState(pa, pb)


class ModelCylinderActuator(_ModelActuatorBase):
    """Valve-controlled double-acting cylinder (position = stroke s in m, 0 … L)."""

    rotary = False

    def __init__(self, config: CylinderConfig, supply: SupplyConfig | None = None,
                 initial_state: ActuatorState | None = None) -> None:
        if not isinstance(config, CylinderConfig):
            raise TypeError(f"config must be a CylinderConfig, got {type(config).__name__}")
        supply = supply or SupplyConfig()
        super().__init__(cylinder_core_parameters(config), supply)
        self.config = config
        self.reset(initial_state)

    def _default_position(self) -> float:
        return 0.5 * self.config.stroke_m

    def equilibrium_state(self, load: float, position: float,
                          back_pressure_pa: float = DEFAULT_BACK_PRESSURE_PA) -> ActuatorState:
        """Pressures with F = p_A·A_A − p_B·A_B = load (N) at rest, valve closed.

        The loaded chamber carries the force, the other one sits at
        ``back_pressure_pa``: load ≥ back_pressure·(A_A − A_B) → p_B = p_back,
        p_A = (F + p_back·A_B)/A_A; otherwise p_A = p_back, p_B = (p_back·A_A − F)/A_B."""
        cfg = self.config
        if not math.isfinite(load):
            raise ValueError(f"load must be finite, got {load!r}")
        if not (math.isfinite(position) and 0.0 <= position <= cfg.stroke_m):
            raise ValueError(f"position must be within the stroke [0, {cfg.stroke_m}] m, got {position!r}")
        if not (math.isfinite(back_pressure_pa) and back_pressure_pa > 0.0):
            raise ValueError(f"back_pressure_pa must be > 0 (absolute), got {back_pressure_pa!r}")
        aa, ab = cfg.area_a_m2, cfg.area_b_m2
        pa = (load + back_pressure_pa * ab) / aa
        pb = back_pressure_pa
        if pa < back_pressure_pa:
            pa = back_pressure_pa
            pb = (back_pressure_pa * aa - load) / ab
        return self._check_equilibrium(pa, pb, load)


class ModelMotorActuator(_ModelActuatorBase):
    """Valve-controlled hydraulic motor with gear (position = joint angle in rad)."""

    rotary = True

    def __init__(self, config: MotorConfig, supply: SupplyConfig | None = None,
                 initial_state: ActuatorState | None = None) -> None:
        if not isinstance(config, MotorConfig):
            raise TypeError(f"config must be a MotorConfig, got {type(config).__name__}")
        supply = supply or SupplyConfig()
        super().__init__(motor_core_parameters(config), supply)
        self.config = config
        self.reset(initial_state)

    def _default_position(self) -> float:
        lo, hi = self.config.angle_min_rad, self.config.angle_max_rad
        if math.isfinite(lo) and math.isfinite(hi):
            return 0.5 * (lo + hi)
        return 0.0

    def equilibrium_state(self, load: float, position: float,
                          back_pressure_pa: float = DEFAULT_BACK_PRESSURE_PA) -> ActuatorState:
        """Pressures with T = N·D·(p_A − p_B) = load (N·m) at rest; the other port at back pressure."""
        cfg = self.config
        if not math.isfinite(load):
            raise ValueError(f"load must be finite, got {load!r}")
        if not (math.isfinite(position) and cfg.angle_min_rad <= position <= cfg.angle_max_rad):
            raise ValueError(f"position must be within [{cfg.angle_min_rad}, {cfg.angle_max_rad}] rad, "
                             f"got {position!r}")
        if not (math.isfinite(back_pressure_pa) and back_pressure_pa > 0.0):
            raise ValueError(f"back_pressure_pa must be > 0 (absolute), got {back_pressure_pa!r}")
        dp = load / (cfg.gear_ratio * cfg.displacement_m3_rad)
        if dp >= 0.0:
            pa, pb = back_pressure_pa + dp, back_pressure_pa
        else:
            pa, pb = back_pressure_pa, back_pressure_pa - dp
        return self._check_equilibrium(pa, pb, load)
