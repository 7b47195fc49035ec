"""Forwarder crane hydraulic parameter set and actuator sizing.

PROVISIONAL REQUIREMENTS: the machine specification is being written in
parallel; ``fidelity/`` will later check the spec's loads against the
``JOINT_REQUIREMENTS`` table below.  The sizing is *computed* from the
requirements (nothing here is a hand-picked result):

* Cylinders: smallest ISO 3320 bore whose piston-side pressure for the
  worst-case static load stays ≤ 80 % of system pressure,
  ``p_A = (F + p_T·A_B)/A_A ≤ 0.8·p_sys`` with ``F = T_joint/arm`` (direct
  cylinders: F = load); rod = ISO 3320 rod nearest 0.63·bore (area ratio ≈ 1.6),
  respecting a per-joint minimum bore (buckling of the long telescope rod).
* Motors: smallest standard displacement (cm³/rev) with
  ``p_A = T/(N·η_m·D) + p_T ≤ 0.8·p_sys``.
* Valve rated flow (at Δp_nom = LS margin, compensated) so that full command
  gives the required no-load speed: ``Q_nom = A_A·v_stroke`` (cylinder,
  v_stroke = k·arm·ω) or ``Q_nom = D·N·ω`` (motor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .actuator import ModelCylinderActuator, ModelMotorActuator
from .circuit import HydraulicCircuit
from .components import CylinderConfig, MotorConfig, SupplyConfig, ValveConfig

__all__ = ["JointRequirement", "SizingRow", "FORWARDER_SUPPLY", "JOINT_REQUIREMENTS", "ISO3320_BORES_M",
           "ISO3320_RODS_M", "MOTOR_DISPLACEMENTS_CM3_REV", "PRESSURE_UTILISATION_LIMIT", "size_joint",
           "forwarder_sizing", "forwarder_actuator_configs", "build_forwarder_actuators", "build_forwarder_circuit",
           "sizing_table_markdown"]

#: System pressure 24 MPa, relief 26 MPa, LS margin 2 MPa, pump 180 l/min, tank 0.1 MPa.
FORWARDER_SUPPLY = SupplyConfig(system_pressure_pa=24.0e6, relief_pressure_pa=26.0e6, margin_pressure_pa=2.0e6,
                                max_flow_m3_s=180.0 / 60000.0, tank_pressure_pa=1.0e5)

#: Static load must need ≤ 80 % of system pressure.
PRESSURE_UTILISATION_LIMIT = 0.8

#: ISO 3320 cylinder bores (preferred + secondary series), m.
ISO3320_BORES_M = tuple(d * 1e-3 for d in (25, 32, 40, 50, 63, 80, 90, 100, 110, 125, 140, 160, 180, 200, 250))
#: ISO 3320 piston-rod diameters, m.
ISO3320_RODS_M = tuple(d * 1e-3 for d in (12, 14, 16, 18, 20, 22, 25, 28, 32, 36, 40, 45, 50, 56, 63, 70, 80, 90,
                                           100, 110, 125, 140, 160))
#: Common orbital/radial-piston motor displacements, cm³/rev.
MOTOR_DISPLACEMENTS_CM3_REV = (8, 12.5, 20, 32, 40, 50, 63, 80, 100, 125, 160, 200, 250, 315, 400, 500, 630, 800)

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class JointRequirement:
    """Provisional requirement of one actuated joint.

    ``load`` is the worst-case static joint load (N·m for revolute joints and
    motors, N for the direct telescope), ``speed`` the required no-load joint
    speed (rad/s or m/s), ``joint_range`` rad or m.  For lever cylinders the
    stroke rate is ``stroke_rate_factor·arm_m·ω`` and the force ``load/arm_m``
    (grapple: one cylinder between the two jaw levers → factor 2, force = τ_jaw/arm)."""

    name: str
    joint: str
    kind: str  # "cylinder" | "motor"
    load: float
    speed: float
    joint_range: float
    arm_m: float | None = None
    stroke_m: float | None = None
    stroke_rate_factor: float = 1.0
    gear_ratio: float = 1.0
    min_bore_m: float = 0.0
    load_holding_a: bool = False
    hose_volume_m3: float = 2.0e-4
    note: str = ""


JOINT_REQUIREMENTS: tuple[JointRequirement, ...] = (
    JointRequirement("slew", "j1", "motor", load=12.0e3, speed=25 * _DEG, joint_range=140 * _DEG, gear_ratio=12.0,
                     note="12 kN·m with the machine inclined 10°; motor + pinion on slew ring, N = 12"),
    JointRequirement("boom_lift", "j2", "cylinder", load=45.0e3, speed=20 * _DEG, joint_range=70 * _DEG, arm_m=0.5,
                     stroke_m=0.68, load_holding_a=True,
                     note="arm 0.29–0.74 m over the range, 0.5 m used for sizing; stroke 0.65 m needed by the mounts"),
    JointRequirement("jib_tilt", "j3", "cylinder", load=18.0e3, speed=20 * _DEG, joint_range=70 * _DEG, arm_m=0.4,
                     stroke_m=0.40, load_holding_a=True, note="stroke 0.36 m needed by the mounts"),
    JointRequirement("telescope", "j4", "cylinder", load=6.0e3, speed=0.5, joint_range=1.5, arm_m=None, stroke_m=1.5,
                     min_bore_m=0.05, hose_volume_m3=3.0e-4,
                     note="direct; min bore 50 mm: Ø32 rod, Euler buckling ≈ 12 kN (2× load) at 1.5 m"),
    JointRequirement("rotator", "j7", "motor", load=0.6e3, speed=60 * _DEG, joint_range=180 * _DEG, gear_ratio=1.0,
                     hose_volume_m3=3.0e-4, note="direct-drive rotator motor"),
    JointRequirement("grapple", "j8+j9", "cylinder", load=5.0e3, speed=60 * _DEG, joint_range=75 * _DEG, arm_m=0.12,
                     stroke_m=2 * 0.12 * 75 * _DEG, stroke_rate_factor=2.0, hose_volume_m3=3.0e-4,
                     note="one cylinder between both jaw levers: 5 kN·m per jaw, both jaws move"),
)


@dataclass(frozen=True)
class SizingRow:
    """Result of sizing one joint (SI units)."""

    name: str
    joint: str
    kind: str
    required_force: float  # N at the cylinder or N·m at the joint
    bore_m: float | None
    rod_m: float | None
    displacement_cm3_rev: float | None
    gear_ratio: float
    stroke_m: float | None
    static_pressure_pa: float
    pressure_utilisation: float
    actuator_speed: float  # m/s stroke rate or rad/s motor speed
    rated_flow_m3_s: float
    required_joint_speed: float


def _nearest_rod(bore: float) -> float:
    return min((r for r in ISO3320_RODS_M if r < 0.8 * bore), key=lambda r: abs(r - 0.63 * bore))


def size_joint(req: JointRequirement, supply: SupplyConfig = FORWARDER_SUPPLY,
               mechanical_efficiency: float = 0.92) -> SizingRow:
    """Size one joint against ``req`` (see module docstring)."""
    p_allow = PRESSURE_UTILISATION_LIMIT * supply.system_pressure_pa
    pt = supply.tank_pressure_pa
    if req.kind == "cylinder":
        force = req.load / req.arm_m if req.arm_m else req.load
        for bore in ISO3320_BORES_M:
            if bore < req.min_bore_m - 1e-12:
                continue
            rod = _nearest_rod(bore)
            aa = math.pi / 4 * bore**2
            ab = math.pi / 4 * (bore**2 - rod**2)
            p = (force + pt * ab) / aa
            if p <= p_allow:
                break
        else:
            raise ValueError(f"{req.name}: no ISO 3320 bore holds {force:.4g} N at {p_allow:.4g} Pa")
        v = req.speed * (req.arm_m * req.stroke_rate_factor if req.arm_m else 1.0)
        return SizingRow(req.name, req.joint, req.kind, force, bore, rod, None, 1.0, req.stroke_m, p,
                         p / supply.system_pressure_pa, v, aa * v, req.speed)
    if req.kind == "motor":
        for disp in MOTOR_DISPLACEMENTS_CM3_REV:
            d = disp * 1e-6 / (2 * math.pi)
            p = req.load / (req.gear_ratio * mechanical_efficiency * d) + pt
            if p <= p_allow:
                break
        else:
            raise ValueError(f"{req.name}: no motor displacement holds {req.load:.4g} N·m")
        wm = req.gear_ratio * req.speed
        return SizingRow(req.name, req.joint, req.kind, req.load, None, None, disp, req.gear_ratio, None, p,
                         p / supply.system_pressure_pa, wm, d * wm, req.speed)
    raise ValueError(f"{req.name}: unknown actuator kind {req.kind!r}")


def forwarder_sizing(supply: SupplyConfig = FORWARDER_SUPPLY) -> list[SizingRow]:
    """Sizing rows for all joints in ``JOINT_REQUIREMENTS`` order."""
    return [size_joint(r, supply) for r in JOINT_REQUIREMENTS]


def forwarder_actuator_configs(supply: SupplyConfig = FORWARDER_SUPPLY, **valve_overrides
                               ) -> list[tuple[JointRequirement, SizingRow, CylinderConfig | MotorConfig]]:
    """(requirement, sizing row, actuator config) per joint."""
    out = []
    for req in JOINT_REQUIREMENTS:
        row = size_joint(req, supply)
        valve = ValveConfig(rated_flow_m3_s=row.rated_flow_m3_s, rated_pressure_drop_pa=supply.margin_pressure_pa)
        if valve_overrides:
            valve = replace(valve, **valve_overrides)
        if req.kind == "cylinder":
            cfg = CylinderConfig(bore_m=row.bore_m, rod_m=row.rod_m, stroke_m=row.stroke_m, valve=valve,
                                 hose_volume_a_m3=req.hose_volume_m3, hose_volume_b_m3=req.hose_volume_m3,
                                 load_holding_a=req.load_holding_a)
        else:
            half = req.joint_range / 2
            cfg = MotorConfig(displacement_m3_rad=row.displacement_cm3_rev * 1e-6 / (2 * math.pi),
                              gear_ratio=req.gear_ratio, valve=valve, rated_speed_rad_s=row.actuator_speed,
                              rated_pressure_drop_pa=PRESSURE_UTILISATION_LIMIT * supply.system_pressure_pa,
                              hose_volume_a_m3=req.hose_volume_m3, hose_volume_b_m3=req.hose_volume_m3,
                              angle_min_rad=-half, angle_max_rad=half, load_holding_a=req.load_holding_a)
        out.append((req, row, cfg))
    return out


def build_forwarder_actuators(supply: SupplyConfig = FORWARDER_SUPPLY
                              ) -> dict[str, ModelCylinderActuator | ModelMotorActuator]:
    """Model actuators keyed by joint name (slew, boom_lift, jib_tilt, telescope, rotator, grapple)."""
    acts = {}
    for req, _, cfg in forwarder_actuator_configs(supply):
        acts[req.name] = (ModelCylinderActuator(cfg, supply) if isinstance(cfg, CylinderConfig)
                          else ModelMotorActuator(cfg, supply))
    return acts


def build_forwarder_circuit(supply: SupplyConfig = FORWARDER_SUPPLY) -> HydraulicCircuit:
    """All six functions on one shared LS pump, in ``JOINT_REQUIREMENTS`` order."""
    acts = build_forwarder_actuators(supply)
    return HydraulicCircuit(list(acts.values()), supply, names=list(acts.keys()))


def sizing_table_markdown(supply: SupplyConfig = FORWARDER_SUPPLY) -> str:
    """The sizing table as Markdown (reproduced in hydraulics/README.md)."""
    lines = ["| function | joint | actuator | worst-case load | static pressure | % of p_sys | actuator speed | "
             "rated valve flow | joint speed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in forwarder_sizing(supply):
        if row.kind == "cylinder":
            act = f"cyl Ø{row.bore_m * 1e3:.0f}/{row.rod_m * 1e3:.0f} mm, stroke {row.stroke_m:.3f} m"
            load = f"{row.required_force / 1e3:.1f} kN"
            spd = f"{row.actuator_speed:.3f} m/s"
        else:
            act = f"motor {row.displacement_cm3_rev:g} cm³/rev, N = {row.gear_ratio:g}"
            load = f"{row.required_force / 1e3:.2f} kN·m"
            spd = f"{row.actuator_speed * 60 / (2 * math.pi):.1f} rpm"
        js = (f"{row.required_joint_speed:.2f} m/s" if row.name == "telescope"
              else f"{row.required_joint_speed / _DEG:.0f} °/s")
        lines.append(f"| {row.name} | {row.joint} | {act} | {load} | {row.static_pressure_pa / 1e6:.1f} MPa | "
                     f"{100 * row.pressure_utilisation:.0f} % | {spd} | {row.rated_flow_m3_s * 60000:.1f} l/min | {js} |")
    total = sum(r.rated_flow_m3_s for r in forwarder_sizing(supply)) * 60000
    lines.append("")
    lines.append(f"Sum of rated flows: {total:.1f} l/min vs pump {supply.max_flow_m3_s * 60000:.0f} l/min "
                 "(flow sharing scales all functions when exceeded).")
    return "\n".join(lines)
