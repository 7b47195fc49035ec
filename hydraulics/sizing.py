"""Actuator sizing from a drive requirement: cylinder bore/rod or motor displacement and the valve's rated flow.

Generic (no machine numbers; a machine states its requirements, e.g. ``fidelity.crane_drives``):

* Cylinders: smallest ISO 3320 bore whose piston-side pressure for the worst-case static load stays ≤ 80 % of
  system pressure, ``p_A = (F + p_T·A_B)/A_A ≤ 0.8·p_sys`` with ``F = T_joint/lever`` (direct cylinders:
  F = load); rod = ISO 3320 rod nearest 0.63·bore (area ratio ≈ 1.6), respecting a minimum bore (buckling of a
  long rod).
* Motors: smallest standard displacement (cm³/rev) with ``p_A = T/(N·η_m·D) + p_T ≤ 0.8·p_sys``.
* Valve rated flow (at Δp_nom = LS margin, compensated) so that full command gives the required no-load speed:
  ``Q_nom = A_A·v_stroke`` (cylinder, v_stroke = k·lever·ω) or ``Q_nom = D·N·ω`` (motor).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

from .components import CylinderConfig, MotorConfig, SupplyConfig, ValveConfig

__all__ = ["DriveRequirement", "SizingRow", "SizedDrive", "ISO3320_BORES_M", "ISO3320_RODS_M",
           "MOTOR_DISPLACEMENTS_CM3_REV", "PRESSURE_UTILISATION_LIMIT", "MECHANICAL_EFFICIENCY", "size_drive",
           "actuator_config", "sized_drives", "sizing_table_markdown"]

#: Static load must need ≤ 80 % of system pressure.
PRESSURE_UTILISATION_LIMIT = 0.8
#: Motor mechanical efficiency assumed when sizing the displacement.
MECHANICAL_EFFICIENCY = 0.92

#: ISO 3320 cylinder bores (preferred + secondary series), m.
ISO3320_BORES_M = tuple(d * 1e-3 for d in (25, 32, 40, 50, 63, 80, 90, 100, 110, 125, 140, 160, 180, 200, 250))
#: ISO 3320 piston-rod diameters, m.
ISO3320_RODS_M = tuple(d * 1e-3 for d in (12, 14, 16, 18, 20, 22, 25, 28, 32, 36, 40, 45, 50, 56, 63, 70, 80, 90,
                                           100, 110, 125, 140, 160))
#: Common orbital/radial-piston motor displacements, cm³/rev.
MOTOR_DISPLACEMENTS_CM3_REV = (8, 12.5, 20, 32, 40, 50, 63, 80, 100, 125, 160, 200, 250, 315, 400, 500, 630, 800)


@dataclass(frozen=True)
class DriveRequirement:
    """What one hydraulic drive must do, in SI units.

    Attributes:
        name: the function's name; joint: the joint(s) it drives, as a label (e.g. ``j8+j9``).
        kind: ``cylinder`` or ``motor``.
        load: worst-case static joint load, N·m (lever cylinders, motors) or N (direct cylinder).
        speed: required no-load joint speed, rad/s or m/s.
        joint_range: the joint's travel, rad or m (a motor's end stops: ±half of it).
        lever_m: lever cylinders: the load acts through F = load/lever_m and the stroke rate is
            ``stroke_rate_factor·lever_m·ω`` (None: direct cylinder or motor).
        stroke_m: cylinder stroke, m (None for motors).
        stroke_rate_factor: stroke per lever per joint angle (2 for one cylinder between two jaw levers).
        gear_ratio: motor rad per joint rad.
        min_bore_m: smallest bore allowed, m.
        load_holding_a: load-holding valve on the A side.
        hose_volume_m3: hose volume of each chamber side, m³.
        bore_m, rod_m: a given cylinder (the machine's own) instead of the smallest standard bore that holds the load
            (rod: the standard rod nearest 0.63·bore when only the bore is given); it must still hold the load at
            ≤ 80 % of system pressure.
        displacement_cm3_rev: a given motor displacement, cm³/rev (the same condition).
        rated_flow_m3_s: a given valve rated flow, m³/s, instead of the flow that gives ``speed`` at full command.
    """

    name: str
    joint: str
    kind: str  # "cylinder" | "motor"
    load: float
    speed: float
    joint_range: float
    lever_m: float | None = None
    stroke_m: float | None = None
    stroke_rate_factor: float = 1.0
    gear_ratio: float = 1.0
    min_bore_m: float = 0.0
    load_holding_a: bool = False
    hose_volume_m3: float = 2.0e-4
    bore_m: float | None = None
    rod_m: float | None = None
    displacement_cm3_rev: float | None = None
    rated_flow_m3_s: float | None = None


@dataclass(frozen=True)
class SizingRow:
    """Result of sizing one drive (SI units)."""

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


@dataclass(frozen=True)
class SizedDrive:
    """A drive requirement, its sizing row and the actuator config built from it."""

    requirement: DriveRequirement
    row: SizingRow
    config: CylinderConfig | MotorConfig


def _nearest_rod(bore: float) -> float:
    return min((r for r in ISO3320_RODS_M if r < 0.8 * bore), key=lambda r: abs(r - 0.63 * bore))


def size_drive(req: DriveRequirement, supply: SupplyConfig,
               mechanical_efficiency: float = MECHANICAL_EFFICIENCY) -> SizingRow:
    """Size one drive against ``req`` on ``supply`` (see module docstring; a size or flow the requirement gives is
    taken as given); ValueError when no standard size, or the given one, holds the load."""
    p_allow = PRESSURE_UTILISATION_LIMIT * supply.system_pressure_pa
    pt = supply.tank_pressure_pa
    if req.kind == "cylinder":
        force = req.load / req.lever_m if req.lever_m else req.load
        if req.rod_m is not None and req.bore_m is None:
            raise ValueError(f"{req.name}: a given rod needs a given bore")
        for bore in (req.bore_m,) if req.bore_m is not None else ISO3320_BORES_M:
            if bore < req.min_bore_m - 1e-12 and req.bore_m is None:
                continue
            rod = req.rod_m if req.rod_m is not None else _nearest_rod(bore)
            if not 0 < rod < bore:
                raise ValueError(f"{req.name}: rod {rod} m must be thinner than the bore {bore} m")
            aa = math.pi / 4 * bore**2
            ab = math.pi / 4 * (bore**2 - rod**2)
            p = (force + pt * ab) / aa
            if p <= p_allow:
                break
        else:
            if req.bore_m is not None:
                raise ValueError(f"{req.name}: the given bore {bore * 1e3:.4g} mm needs {p / 1e6:.3g} MPa for "
                                 f"{force / 1e3:.4g} kN, above the {p_allow / 1e6:.3g} MPa allowed")
            raise ValueError(f"{req.name}: no ISO 3320 bore holds {force:.4g} N at {p_allow:.4g} Pa")
        v = req.speed * (req.lever_m * req.stroke_rate_factor if req.lever_m else 1.0)
        if req.rated_flow_m3_s is not None:
            v = req.rated_flow_m3_s / aa
        return SizingRow(req.name, req.joint, req.kind, force, bore, rod, None, 1.0, req.stroke_m, p,
                         p / supply.system_pressure_pa, v, aa * v, req.speed)
    if req.kind == "motor":
        given = req.displacement_cm3_rev is not None
        for disp in (req.displacement_cm3_rev,) if given else MOTOR_DISPLACEMENTS_CM3_REV:
            d = disp * 1e-6 / (2 * math.pi)
            p = req.load / (req.gear_ratio * mechanical_efficiency * d) + pt
            if p <= p_allow:
                break
        else:
            if given:
                raise ValueError(f"{req.name}: the given motor of {disp:g} cm³/rev needs {p / 1e6:.3g} MPa for "
                                 f"{req.load / 1e3:.4g} kN·m, above the {p_allow / 1e6:.3g} MPa allowed")
            raise ValueError(f"{req.name}: no motor displacement holds {req.load:.4g} N·m")
        wm = req.gear_ratio * req.speed
        if req.rated_flow_m3_s is not None:
            wm = req.rated_flow_m3_s / d
        return SizingRow(req.name, req.joint, req.kind, req.load, None, None, disp, req.gear_ratio, None, p,
                         p / supply.system_pressure_pa, wm, d * wm, req.speed)
    raise ValueError(f"{req.name}: unknown actuator kind {req.kind!r}")


def actuator_config(req: DriveRequirement, row: SizingRow, supply: SupplyConfig,
                    **valve_overrides) -> CylinderConfig | MotorConfig:
    """The actuator config of a sized drive: valve rated at ``row``'s flow over the LS margin; a cylinder of the
    row's bore/rod and the requirement's stroke; a motor of the row's displacement with end stops at ±half the
    joint range. ``valve_overrides``: ValveConfig fields to replace."""
    valve = ValveConfig(rated_flow_m3_s=row.rated_flow_m3_s, rated_pressure_drop_pa=supply.margin_pressure_pa)
    if valve_overrides:
        valve = replace(valve, **valve_overrides)
    if req.kind == "cylinder":
        return CylinderConfig(bore_m=row.bore_m, rod_m=row.rod_m, stroke_m=row.stroke_m, valve=valve,
                              hose_volume_a_m3=req.hose_volume_m3, hose_volume_b_m3=req.hose_volume_m3,
                              load_holding_a=req.load_holding_a)
    half = req.joint_range / 2
    return MotorConfig(displacement_m3_rad=row.displacement_cm3_rev * 1e-6 / (2 * math.pi),
                       gear_ratio=req.gear_ratio, valve=valve, rated_speed_rad_s=row.actuator_speed,
                       rated_pressure_drop_pa=PRESSURE_UTILISATION_LIMIT * supply.system_pressure_pa,
                       hose_volume_a_m3=req.hose_volume_m3, hose_volume_b_m3=req.hose_volume_m3,
                       angle_min_rad=-half, angle_max_rad=half, load_holding_a=req.load_holding_a)


def sized_drives(requirements: Iterable[DriveRequirement], supply: SupplyConfig) -> dict[str, SizedDrive]:
    """Requirement, sizing row and actuator config per drive, keyed by name in the requirements' order."""
    out = {}
    for req in requirements:
        row = size_drive(req, supply)
        out[req.name] = SizedDrive(req, row, actuator_config(req, row, supply))
    return out


def sizing_table_markdown(rows: Iterable[SizingRow], supply: SupplyConfig) -> str:
    """The sizing rows as a Markdown table, with the sum of rated flows against the pump's. Joint speeds of
    cylinders without a lever (direct, linear joints) in m/s, the others in °/s."""
    rows = list(rows)
    lines = ["| function | joint | actuator | worst-case load | static pressure | % of p_sys | actuator speed | "
             "rated valve flow | joint speed |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        if row.kind == "cylinder":
            act = f"cyl Ø{row.bore_m * 1e3:.0f}/{row.rod_m * 1e3:.0f} mm, stroke {row.stroke_m:.3f} m"
            load = f"{row.required_force / 1e3:.1f} kN"
            spd = f"{row.actuator_speed:.3f} m/s"
        else:
            act = f"motor {row.displacement_cm3_rev:g} cm³/rev, N = {row.gear_ratio:g}"
            load = f"{row.required_force / 1e3:.2f} kN·m"
            spd = f"{row.actuator_speed * 60 / (2 * math.pi):.1f} rpm"
        linear = row.kind == "cylinder" and row.actuator_speed == row.required_joint_speed
        js = (f"{row.required_joint_speed:.2f} m/s" if linear
              else f"{math.degrees(row.required_joint_speed):.0f} °/s")
        lines.append(f"| {row.name} | {row.joint} | {act} | {load} | {row.static_pressure_pa / 1e6:.1f} MPa | "
                     f"{100 * row.pressure_utilisation:.0f} % | {spd} | {row.rated_flow_m3_s * 60000:.1f} l/min | "
                     f"{js} |")
    total = sum(r.rated_flow_m3_s for r in rows) * 60000
    lines.append("")
    lines.append(f"Sum of rated flows: {total:.1f} l/min vs pump {supply.max_flow_m3_s * 60000:.0f} l/min "
                 "(flow sharing scales all functions when exceeded).")
    return "\n".join(lines)
