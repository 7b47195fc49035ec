"""Hydraulic component models: configuration dataclasses and pure functions.

Every quantity is SI (Pa, m, m², m³, m³/s, N, N·m, s).  Pressures are absolute.
The equations are the lumped-fluid ("lumped volume") model used by the LUT
crane models (Handroos/Vilenius semi-empirical orifice, effective bulk modulus
after Exudyn ``ObjectConnectorHydraulicActuatorSimple`` / LUT
``EffectiveBulkModulus.m``), see ``hydraulics/README.md`` for the full list of
equations and sources.

The pure functions of this module evaluate single laws of the hydraulic core
(``hydraulics/_core/core.c``, through ctypes): the formulas exist once, in C,
and these functions give scripts and tests scalar access to them.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field

from ._core.binding import load as _core

#: Default pressure sub-step of the core inside one actuator/circuit step (``max_substep_s``), s.
DEFAULT_SUBSTEP_S = 2.5e-4

__all__ = [
    "FluidConfig",
    "ValveConfig",
    "FrictionConfig",
    "EndStopConfig",
    "SupplyConfig",
    "DEFAULT_SUBSTEP_S",
    "CylinderConfig",
    "MotorConfig",
    "orifice_flow",
    "orifice_flow_derivative",
    "smooth_min",
    "valve_opening",
    "cavitation_factor",
    "cavitation_excess",
    "effective_bulk_modulus",
    "stribeck_friction",
    "end_stop_force",
    "stribeck_friction_slope",
    "end_stop_slopes",
    "spool_step",
    "valve_flow_coefficient",
]


def _require(cond: bool, msg: str) -> None:
    if not cond:
        raise ValueError(msg)


def _finite_positive(name: str, value: float) -> None:
    _require(math.isfinite(value) and value > 0.0, f"{name} must be a finite value > 0, got {value!r}")


def _finite_nonneg(name: str, value: float) -> None:
    _require(math.isfinite(value) and value >= 0.0, f"{name} must be a finite value >= 0, got {value!r}")


# ---------------------------------------------------------------------------
# Configurations
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FluidConfig:
    """Oil and container compliance.

    Effective bulk modulus of a chamber of total volume V with hose volume V_h
    (LUT ``EffectiveBulkModulus.m``; Exudyn ``useChamberVolumeChange``)::

        1/β_e = 1/(β_oil·φ(p)) + (V − V_h)/(V·β_cyl) + V_h/(V·β_hose)

    φ(p) is the air-release / cavitation factor (smoothstep, LUT PVG32 model
    uses the same cubic with a 3 MPa transition)::

        u = clamp((p − p_floor)/(p_tr − p_floor), 0, 1)
        φ = φ_min + (1 − φ_min)·(3u² − 2u³)

    Pressures are additionally clipped to ``cavitation_floor_pa`` after every
    sub-step (vapour pressure: the chamber fills with vapour/air instead of
    going to negative absolute pressure).
    """

    oil_bulk_modulus_pa: float = 1.65e9
    cylinder_bulk_modulus_pa: float = 2.1e11
    hose_bulk_modulus_pa: float = 7.0e8
    cavitation_floor_pa: float = 5.0e3
    cavitation_transition_pa: float = 5.0e5
    min_modulus_fraction: float = 0.02

    def __post_init__(self) -> None:
        _finite_positive("oil_bulk_modulus_pa (bulk modulus)", self.oil_bulk_modulus_pa)
        _finite_positive("cylinder_bulk_modulus_pa (bulk modulus)", self.cylinder_bulk_modulus_pa)
        _finite_positive("hose_bulk_modulus_pa (bulk modulus)", self.hose_bulk_modulus_pa)
        _finite_positive("cavitation_floor_pa", self.cavitation_floor_pa)
        _require(
            math.isfinite(self.cavitation_transition_pa) and self.cavitation_transition_pa > self.cavitation_floor_pa,
            f"cavitation_transition_pa ({self.cavitation_transition_pa!r}) must be > cavitation_floor_pa "
            f"({self.cavitation_floor_pa!r})",
        )
        _require(
            0.0 < self.min_modulus_fraction <= 1.0,
            f"min_modulus_fraction must be in (0, 1], got {self.min_modulus_fraction!r}",
        )


@dataclass(frozen=True)
class ValveConfig:
    """Proportional 4/3 directional valve (closed centre, LS, post-compensated).

    * Spool: second order, ``ẍ_v = ω²(u − x_v) − 2ζω ẋ_v`` with ω = 2π·f_bw.
    * Overlap/deadband d: effective opening ``x = sign(x_v)·max(|x_v| − d, 0)/(1 − d)``.
    * Meter-in edges P→A / P→B: ``Q = C_in·x·q(Δp_in)`` with the compensated
      pressure drop Δp_in (``hydraulics/_core/core.c``, docs/hydraulics.md).
    * Meter-out edges A→T / B→T: ``Q = C_out·|x|·q(p − p_T)``.
    * ``C_in = rated_flow_m3_s/sqrt(rated_pressure_drop_pa)`` (LUT convention
      C_v = Q_nom/(x_nom·sqrt(Δp_nom)) with x_nom = 1), ``C_out = meter_out_factor·C_in``.
    * Laminar transition: ``q(Δp) = Δp/(Δp² + Δp_tr²)^(1/4)`` (C∞ smooth,
      → sign(Δp)·sqrt(|Δp|) for |Δp| ≫ Δp_tr, slope 1/sqrt(Δp_tr) at 0).
    * Closed-centre spool leakage chamber→tank: ``Q = k_s·(p − p_T)`` (zero on a
      side equipped with a load-holding valve).
    """

    rated_flow_m3_s: float
    rated_pressure_drop_pa: float = 2.0e6
    meter_out_factor: float = 1.5
    deadband: float = 0.05
    spool_bandwidth_hz: float = 15.0
    spool_damping: float = 0.8
    laminar_transition_pa: float = 5.0e4
    spool_leakage_m3_s_pa: float = 5.0e-14

    def __post_init__(self) -> None:
        _finite_positive("rated_flow_m3_s", self.rated_flow_m3_s)
        _finite_positive("rated_pressure_drop_pa", self.rated_pressure_drop_pa)
        _finite_positive("meter_out_factor", self.meter_out_factor)
        _require(0.0 <= self.deadband < 1.0, f"deadband must be in [0, 1), got {self.deadband!r}")
        _finite_positive("spool_bandwidth_hz", self.spool_bandwidth_hz)
        _finite_positive("spool_damping", self.spool_damping)
        _finite_positive("laminar_transition_pa", self.laminar_transition_pa)
        _finite_nonneg("spool_leakage_m3_s_pa", self.spool_leakage_m3_s_pa)

    @property
    def meter_in_coefficient(self) -> float:
        """C_in in m³/(s·√Pa)."""
        return valve_flow_coefficient(self.rated_flow_m3_s, self.rated_pressure_drop_pa)

    @property
    def meter_out_coefficient(self) -> float:
        """C_out in m³/(s·√Pa)."""
        return self.meter_out_factor * self.meter_in_coefficient


@dataclass(frozen=True)
class FrictionConfig:
    """Seal friction, smooth Stribeck + viscous (Andersson, Söderberg, Björklund 2007;
    LUT uses Fc=210 N, Fs=300 N, σ=330 N·s/m, v_s=5 mm/s)::

        F_f(v) = [F_c + (F_s − F_c)·exp(−(v/v_s)²)]·tanh(v/v_t) + σ·v

    Units follow the actuator coordinate: N and N·s/m for cylinders,
    N·m and N·m·s/rad for motors (at the joint).
    """

    coulomb: float = 300.0
    static: float = 450.0
    stribeck_velocity: float = 5.0e-3
    tanh_velocity: float = 1.0e-3
    viscous: float = 2.0e3

    def __post_init__(self) -> None:
        _finite_nonneg("friction coulomb", self.coulomb)
        _finite_nonneg("friction static", self.static)
        _finite_positive("friction stribeck_velocity", self.stribeck_velocity)
        _finite_positive("friction tanh_velocity", self.tanh_velocity)
        _finite_nonneg("friction viscous", self.viscous)


@dataclass(frozen=True)
class EndStopConfig:
    """Cushioned end stop: one-sided spring-damper acting beyond the range::

        δ = penetration beyond the limit (≥ 0),  F = −(k·δ + c·δ̇·min(δ/δ_c, 1)), pushing only

    The damping ramps in over ``cushion_length`` (Hunt–Crossley-like), so the
    force is continuous at contact.  Units: N/m, N·s/m, m (cylinders) or
    N·m/rad, N·m·s/rad, rad (motors)."""

    stiffness: float = 5.0e7
    damping: float = 1.0e5
    cushion_length: float = 1.0e-3

    def __post_init__(self) -> None:
        _finite_positive("end stop stiffness", self.stiffness)
        _finite_nonneg("end stop damping", self.damping)
        _finite_positive("end stop cushion_length", self.cushion_length)


@dataclass(frozen=True)
class SupplyConfig:
    """Load-sensing variable-displacement pump with pressure cut-off + relief valve.

    * Pump pressure ``p_P = min(max_i p_LS,i + Δp_margin, p_relief)``
      (smooth min); standby ``p_T + Δp_margin`` when all valves are centred.
    * Flow ``Q_P = Σ Q_in,i ≤ Q_max``.  When the demands exceed Q_max the pump
      pressure sags so the common spool pressure drop becomes
      ``s²·Δp_margin`` with ``s = Q_max/Σ demand``: with flow-sharing
      (post-compensated) LS valves every function gets the same fraction s
      of its demand.
    """

    system_pressure_pa: float = 24.0e6
    relief_pressure_pa: float = 26.0e6
    margin_pressure_pa: float = 2.0e6
    max_flow_m3_s: float = 180.0 / 60000.0
    tank_pressure_pa: float = 1.0e5

    def __post_init__(self) -> None:
        _finite_positive("system_pressure_pa", self.system_pressure_pa)
        _finite_positive("margin_pressure_pa", self.margin_pressure_pa)
        _finite_positive("max_flow_m3_s", self.max_flow_m3_s)
        _finite_positive("tank_pressure_pa", self.tank_pressure_pa)
        _require(
            math.isfinite(self.relief_pressure_pa) and self.relief_pressure_pa >= self.system_pressure_pa,
            f"relief_pressure_pa ({self.relief_pressure_pa!r}) must be >= system_pressure_pa "
            f"({self.system_pressure_pa!r})",
        )
        _require(
            self.tank_pressure_pa + self.margin_pressure_pa < self.relief_pressure_pa,
            "tank_pressure_pa + margin_pressure_pa must be below relief_pressure_pa",
        )


@dataclass(frozen=True)
class CylinderConfig:
    """Double-acting differential cylinder.

    Chamber volumes (A = piston side, B = rod side, s = stroke coordinate
    0 … L, extension positive)::

        V_A = V_hA + A_A·s,    V_B = V_hB + A_B·(L − s)

    Force on the rod along +s: ``F = p_A·A_A − p_B·A_B − F_f(ṡ) + F_stop``.
    Internal (piston seal) leakage ``Q_AB = k_i·(p_A − p_B)``.
    """

    bore_m: float
    rod_m: float
    stroke_m: float
    valve: ValveConfig
    hose_volume_a_m3: float = 2.0e-4
    hose_volume_b_m3: float = 2.0e-4
    internal_leakage_m3_s_pa: float = 1.0e-14
    load_holding_a: bool = False
    load_holding_b: bool = False
    fluid: FluidConfig = field(default_factory=FluidConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    end_stop: EndStopConfig = field(default_factory=EndStopConfig)
    max_substep_s: float = DEFAULT_SUBSTEP_S
    newton_iterations: int = 2

    def __post_init__(self) -> None:
        _finite_positive("bore_m (piston area would be <= 0)", self.bore_m)
        _require(
            math.isfinite(self.rod_m) and 0.0 <= self.rod_m < self.bore_m,
            f"rod_m must be in [0, bore_m={self.bore_m!r}) (rod-side area must be > 0), got {self.rod_m!r}",
        )
        _finite_positive("stroke_m", self.stroke_m)
        _finite_positive("hose_volume_a_m3 (dead volume)", self.hose_volume_a_m3)
        _finite_positive("hose_volume_b_m3 (dead volume)", self.hose_volume_b_m3)
        _finite_nonneg("internal_leakage_m3_s_pa", self.internal_leakage_m3_s_pa)
        _finite_positive("max_substep_s", self.max_substep_s)
        _require(1 <= int(self.newton_iterations) <= 20, "newton_iterations must be in 1..20")

    @property
    def area_a_m2(self) -> float:
        """Piston area A_A = π/4·D² (m²)."""
        return math.pi / 4.0 * self.bore_m**2

    @property
    def area_b_m2(self) -> float:
        """Annulus area A_B = π/4·(D² − d²) (m²)."""
        return math.pi / 4.0 * (self.bore_m**2 - self.rod_m**2)


@dataclass(frozen=True)
class MotorConfig:
    """Rotary hydraulic motor driving a joint through a gear of ratio N.

    Motor angle θ_m = N·θ_joint.  Displacement D in m³/rad (= cm³/rev·1e-6/2π).
    * Flow consumed: ``Q = D·ω_m + k_L·(p_A − p_B)``; k_L is set from the
      volumetric efficiency at the rated point:
      ``k_L = D·ω_rated·(1/η_v − 1)/Δp_rated`` (so Q = D·ω/η_v there).
    * Joint torque: ``T = N·[D·(p_A − p_B) − (1 − η_m)·D·|p_A − p_B|·tanh(ω_m/ω_t)] − T_f(ω) + T_stop``
      (η_m applied as pressure-proportional Coulomb loss, so T = η_m·D·Δp·N when motoring).
    """

    displacement_m3_rad: float
    gear_ratio: float
    valve: ValveConfig
    mechanical_efficiency: float = 0.92
    volumetric_efficiency: float = 0.95
    rated_speed_rad_s: float = 10.0
    rated_pressure_drop_pa: float = 20.0e6
    motor_volume_m3: float = 1.0e-4
    hose_volume_a_m3: float = 2.0e-4
    hose_volume_b_m3: float = 2.0e-4
    angle_min_rad: float = -math.inf
    angle_max_rad: float = math.inf
    loss_tanh_speed_rad_s: float = 0.05
    load_holding_a: bool = False
    load_holding_b: bool = False
    fluid: FluidConfig = field(default_factory=FluidConfig)
    friction: FrictionConfig = field(
        default_factory=lambda: FrictionConfig(coulomb=20.0, static=30.0, stribeck_velocity=0.01,
                                               tanh_velocity=2e-3, viscous=50.0)
    )
    end_stop: EndStopConfig = field(
        default_factory=lambda: EndStopConfig(stiffness=5.0e7, damping=1.0e6, cushion_length=1e-3)
    )
    max_substep_s: float = DEFAULT_SUBSTEP_S
    newton_iterations: int = 2

    def __post_init__(self) -> None:
        _finite_positive("displacement_m3_rad", self.displacement_m3_rad)
        _finite_positive("gear_ratio", self.gear_ratio)
        _require(0.0 < self.mechanical_efficiency <= 1.0, "mechanical_efficiency must be in (0, 1]")
        _require(0.0 < self.volumetric_efficiency <= 1.0, "volumetric_efficiency must be in (0, 1]")
        _finite_positive("rated_speed_rad_s", self.rated_speed_rad_s)
        _finite_positive("rated_pressure_drop_pa", self.rated_pressure_drop_pa)
        _finite_positive("motor_volume_m3", self.motor_volume_m3)
        _finite_positive("hose_volume_a_m3 (dead volume)", self.hose_volume_a_m3)
        _finite_positive("hose_volume_b_m3 (dead volume)", self.hose_volume_b_m3)
        _require(self.angle_min_rad < self.angle_max_rad, "angle_min_rad must be < angle_max_rad")
        _finite_positive("loss_tanh_speed_rad_s", self.loss_tanh_speed_rad_s)
        _finite_positive("max_substep_s", self.max_substep_s)
        _require(1 <= int(self.newton_iterations) <= 20, "newton_iterations must be in 1..20")

    @property
    def leakage_m3_s_pa(self) -> float:
        """Cross-port leakage k_L (m³/(s·Pa)) from the volumetric efficiency."""
        q_ideal = self.displacement_m3_rad * self.rated_speed_rad_s
        return q_ideal * (1.0 / self.volumetric_efficiency - 1.0) / self.rated_pressure_drop_pa


# ---------------------------------------------------------------------------
# Pure functions
# ---------------------------------------------------------------------------


def valve_flow_coefficient(rated_flow_m3_s: float, rated_pressure_drop_pa: float, rated_opening: float = 1.0) -> float:
    """C_v = Q_nom/(x_nom·sqrt(Δp_nom)) in m³/(s·√Pa) (LUT ``Get_parameters_Patu.m``)."""
    _finite_positive("rated_flow_m3_s", rated_flow_m3_s)
    _finite_positive("rated_pressure_drop_pa", rated_pressure_drop_pa)
    _finite_positive("rated_opening", rated_opening)
    return rated_flow_m3_s / (rated_opening * math.sqrt(rated_pressure_drop_pa))


def orifice_flow(cv: float, opening: float, dp_pa: float, dp_transition_pa: float) -> float:
    """Sign-aware turbulent orifice with laminar transition (m³/s)::

        Q = C_v·x·Δp/(Δp² + Δp_tr²)^(1/4)

    Equals C_v·x·sign(Δp)·sqrt(|Δp|)·(1 + (Δp_tr/Δp)²)^(−1/4): relative
    deviation from the turbulent law < 0.25·(Δp_tr/Δp)².
    """
    return _core().hc_orifice_flow(cv, opening, dp_pa, dp_transition_pa)


def orifice_flow_derivative(cv: float, opening: float, dp_pa: float, dp_transition_pa: float) -> float:
    """dQ/dΔp of :func:`orifice_flow`: C_v·x·(Δp²/2 + Δp_tr²)/(Δp² + Δp_tr²)^(5/4)."""
    return _core().hc_orifice_flow_derivative(cv, opening, dp_pa, dp_transition_pa)


def smooth_min(a: float, b: float, eps: float) -> float:
    """Smooth minimum ½(a + b − sqrt((a − b)² + ε²)); error ≤ ε/2 vs min(a, b)."""
    return _core().hc_smooth_min(a, b, eps)


def valve_opening(spool_position: float, deadband: float) -> float:
    """Effective metering opening in [−1, 1] from the spool position (overlap d)::

        x = sign(x_v)·max(|x_v| − d, 0)/(1 − d),  x_v clipped to [−1, 1]
    """
    return _core().hc_valve_opening(spool_position, deadband)


def cavitation_factor(pressure_pa: float, fluid: FluidConfig) -> tuple[float, float]:
    """φ(p) and dφ/dp of the air-release bulk-modulus reduction (see FluidConfig)."""
    dphi = ctypes.c_double()
    phi = _core().hc_cavitation_factor(pressure_pa, fluid.cavitation_floor_pa, fluid.cavitation_transition_pa,
                                       fluid.min_modulus_fraction, ctypes.byref(dphi))
    return phi, dphi.value


def cavitation_excess(p0_pa: float, p_pa: float, fluid: FluidConfig) -> float:
    """∫_{p0}^{p} (1/φ(p') − 1) dp' (Pa): the oil's extra compliance, times 1/β_oil, of the air-release reduction
    between two pressures (zero above the transition). The core integrates the chamber volume balance with it
    (stored volume V·∫dp/β)."""
    return _core().hc_cavitation_excess(p0_pa, p_pa, fluid.cavitation_floor_pa, fluid.cavitation_transition_pa,
                                        fluid.min_modulus_fraction)


def effective_bulk_modulus(
    volume_m3: float, hose_volume_m3: float, fluid: FluidConfig, pressure_pa: float | None = None
) -> float:
    """β_e (Pa) of a chamber: 1/β_e = 1/(β_oil·φ) + (V−V_h)/(V·β_cyl) + V_h/(V·β_hose).

    ``pressure_pa=None`` gives the value without cavitation reduction (φ = 1).
    """
    _finite_positive("volume_m3", volume_m3)
    phi = 1.0 if pressure_pa is None else cavitation_factor(pressure_pa, fluid)[0]
    dbeta = ctypes.c_double()
    return _core().hc_bulk_modulus(phi, 0.0, max(volume_m3 - hose_volume_m3, 0.0), min(hose_volume_m3, volume_m3),
                                   fluid.oil_bulk_modulus_pa, fluid.cylinder_bulk_modulus_pa,
                                   fluid.hose_bulk_modulus_pa, ctypes.byref(dbeta))


def stribeck_friction(velocity: float, friction: FrictionConfig) -> float:
    """Seal friction F_f(v) opposing motion (see FrictionConfig); units of the coordinate."""
    return _core().hc_stribeck_friction(velocity, friction.coulomb, friction.static, friction.stribeck_velocity,
                                        friction.tanh_velocity, friction.viscous)


def end_stop_force(position: float, velocity: float, lower: float, upper: float, stop: EndStopConfig) -> float:
    """Cushioned one-sided end-stop force (pushes back into [lower, upper], never pulls)."""
    return _core().hc_end_stop_force(position, velocity, lower, upper, stop.stiffness, stop.damping,
                                     stop.cushion_length)


def stribeck_friction_slope(velocity: float, friction: FrictionConfig) -> float:
    """dF_f/dv of :func:`stribeck_friction` (N·s/m | N·m·s/rad)."""
    return _core().hc_stribeck_friction_slope(velocity, friction.coulomb, friction.static,
                                              friction.stribeck_velocity, friction.tanh_velocity, friction.viscous)


def end_stop_slopes(position: float, velocity: float, lower: float, upper: float,
                    stop: EndStopConfig) -> tuple[float, float]:
    """(∂F/∂position, ∂F/∂velocity) of :func:`end_stop_force`; (0, 0) where the stop is not engaged."""
    kp, kv = ctypes.c_double(), ctypes.c_double()
    _core().hc_end_stop_slopes(position, velocity, lower, upper, stop.stiffness, stop.damping, stop.cushion_length,
                               ctypes.byref(kp), ctypes.byref(kv))
    return kp.value, kv.value


def spool_step(x: float, xdot: float, command: float, h: float, omega: float, zeta: float) -> tuple[float, float]:
    """One backward-Euler step of ẍ = ω²(u − x) − 2ζωẋ (unconditionally stable)::

        ẋ⁺ = (ẋ + hω²(u − x))/(1 + 2ζωh + h²ω²),   x⁺ = x + h·ẋ⁺
    """
    xc, vc = ctypes.c_double(x), ctypes.c_double(xdot)
    _core().hc_spool_step(ctypes.byref(xc), ctypes.byref(vc), command, h, omega, zeta)
    return xc.value, vc.value
