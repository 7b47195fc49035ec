"""The actuator interface and its native (pure Python) implementations.

Co-simulation contract (explicit coupling, one call per multibody step)::

    out = actuator.step(u, position, velocity, dt)      # u ∈ [−1, 1]
    apply out.force  (N along +stroke, or N·m about the joint axis)

Positive u opens P→A (extends a cylinder / turns a motor in +angle).
The position is the stroke s ∈ [0, L] (m) for cylinders and the joint angle
(rad) for motors; velocity is its time derivative.  Pressures are integrated
with the stiff scheme of :mod:`hydraulics.integrator`.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

from .components import CylinderConfig, MotorConfig, SupplyConfig, end_stop_force, stribeck_friction
from .integrator import (
    ChamberParams,
    chamber_params_from_cylinder,
    chamber_params_from_motor,
    integrate_step,
    predict_opening,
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
    (motor, about the joint axis); energies are integrated over the step (J)."""

    force: float
    pressure_a_pa: float
    pressure_b_pa: float
    flow_a_m3_s: float
    flow_b_m3_s: float
    pump_pressure_pa: float
    pump_flow_m3_s: float
    pump_power_w: float
    friction: float
    end_stop: float
    spool_position: float
    valve_opening: float
    flow_scale: float
    pump_energy_j: float
    throttling_loss_j: float
    leakage_loss_j: float
    hydraulic_work_j: float
    compression_energy_j: float
    time_s: float
    required_supply_pa: float
    rotary: bool = False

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


class _ModelActuatorBase(HydraulicActuator):
    """Shared logic of the native actuators (two chambers + valve + own supply)."""

    def __init__(self, params: ChamberParams, supply: SupplyConfig, coordinate_ratio: float) -> None:
        self._prm = params
        self.supply = supply
        self._ratio = coordinate_ratio  # actuator coordinate = ratio · joint coordinate
        self._pa = self._pb = supply.tank_pressure_pa
        self._xv = self._xvd = 0.0
        self._t = 0.0

    # -- demand / sharing ---------------------------------------------------
    def flow_demand_m3_s(self, u: float, dt: float) -> float:
        """Meter-in flow this function would take unsaturated at the end of the step:
        C_in·|x|·q(Δp_margin) (m³/s)."""
        prm = self._prm
        x = predict_opening(prm, self._xv, self._xvd, float(u), dt)
        dp = prm.dp_margin
        return prm.c_in * abs(x) * dp / math.sqrt(math.sqrt(dp * dp + prm.dp_tr * prm.dp_tr))

    @property
    def chamber_params(self) -> ChamberParams:
        """The flat parameter set used by the integrator (read-only use)."""
        return self._prm

    # -- state --------------------------------------------------------------
    def get_state(self) -> ActuatorState:
        return ActuatorState(self._pa, self._pb, self._xv, self._xvd, self._t)

    def set_state(self, state: ActuatorState) -> None:
        if not isinstance(state, ActuatorState):
            raise TypeError(f"state must be an ActuatorState, got {type(state).__name__}")
        self._pa, self._pb = state.pressure_a_pa, state.pressure_b_pa
        self._xv, self._xvd, self._t = state.spool_position, state.spool_velocity_1_s, state.time_s

    def reset(self, state: ActuatorState | None = None) -> None:
        if state is None:
            state = self.equilibrium_state(0.0, self._default_position())
        self.set_state(state)

    @abc.abstractmethod
    def _default_position(self) -> float: ...

    @abc.abstractmethod
    def _output_force(self, pa: float, pb: float, position: float, velocity: float, dt: float
                      ) -> tuple[float, float, float]: ...

    # -- stepping -----------------------------------------------------------
    def step(self, u: float, position: float, velocity: float, dt: float,
             flow_scale: float | None = None) -> ActuatorOutput:
        """Advance one step; ``flow_scale`` (0…1] is set by a :class:`HydraulicCircuit`,
        otherwise the actuator's own pump (``supply.max_flow_m3_s``) limits the flow."""
        _check_inputs(u, position, velocity, dt)
        u = float(u)
        if flow_scale is None:
            demand = self.flow_demand_m3_s(u, dt)
            flow_scale = 1.0 if demand <= self.supply.max_flow_m3_s else self.supply.max_flow_m3_s / demand
        elif not (math.isfinite(flow_scale) and 0.0 < flow_scale <= 1.0):
            raise ValueError(f"flow_scale must be in (0, 1], got {flow_scale!r}")
        r = self._ratio
        res = integrate_step(self._prm, self._pa, self._pb, self._xv, self._xvd, u, r * position, r * velocity,
                             dt, flow_scale)
        self._pa, self._pb, self._xv, self._xvd = res.p_a, res.p_b, res.xv, res.xv_dot
        self._t += dt
        force, fric, stop = self._output_force(res.p_a, res.p_b, position, velocity, dt)
        return ActuatorOutput(
            force=force, pressure_a_pa=res.p_a, pressure_b_pa=res.p_b, flow_a_m3_s=res.flow_a_m3_s,
            flow_b_m3_s=res.flow_b_m3_s, pump_pressure_pa=res.pump_pressure_pa, pump_flow_m3_s=res.pump_flow_m3_s,
            pump_power_w=res.pump_energy_j / dt, friction=fric, end_stop=stop, spool_position=res.xv,
            valve_opening=res.opening, flow_scale=flow_scale, pump_energy_j=res.pump_energy_j,
            throttling_loss_j=res.throttling_loss_j, leakage_loss_j=res.leakage_loss_j,
            hydraulic_work_j=res.hydraulic_work_j, compression_energy_j=res.compression_energy_j, time_s=self._t,
            required_supply_pa=res.required_supply_pa, rotary=self.rotary,
        )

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
        super().__init__(chamber_params_from_cylinder(config, supply), supply, 1.0)
        self.config = config
        self.reset(initial_state)

    def _default_position(self) -> float:
        return 0.5 * self.config.stroke_m

    def _output_force(self, pa, pb, position, velocity, dt):
        cfg = self.config
        fric = stribeck_friction(velocity, cfg.friction)
        stop = end_stop_force(position + velocity * dt, velocity, 0.0, cfg.stroke_m, cfg.end_stop)
        return pa * cfg.area_a_m2 - pb * cfg.area_b_m2 - fric + stop, fric, stop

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
        super().__init__(chamber_params_from_motor(config, supply), supply, config.gear_ratio)
        self.config = config
        self.reset(initial_state)

    def _default_position(self) -> float:
        lo, hi = self.config.angle_min_rad, self.config.angle_max_rad
        if math.isfinite(lo) and math.isfinite(hi):
            return 0.5 * (lo + hi)
        return 0.0

    def _output_force(self, pa, pb, position, velocity, dt):
        cfg = self.config
        n, d = cfg.gear_ratio, cfg.displacement_m3_rad
        dp = pa - pb
        wm = n * velocity
        t_motor = d * dp - (1.0 - cfg.mechanical_efficiency) * d * abs(dp) * math.tanh(wm / cfg.loss_tanh_speed_rad_s)
        fric = stribeck_friction(velocity, cfg.friction)
        stop = end_stop_force(position + velocity * dt, velocity, cfg.angle_min_rad, cfg.angle_max_rad, cfg.end_stop)
        return n * t_motor - fric + stop, fric, stop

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
