"""``check MAP.toml`` (the crane's: ``python -m fidelity.crane_fmu check MAP.toml``): every FMU of a mapping on its
own, beside the model actuator of a machine's sized drive.

Validates every FMU of the mapping (a machine mapping or a single-FMU file; archive, platform binary, variables, units)
before any instantiation, then per function: the FMU and the model actuator of that function (the machine's
:class:`hydraulics.sizing.SizedDrive`) each start at rest against the same static load (``--load-fraction`` of the
function's worst-case load, at mid-stroke / mid-range; the FMU through ``[state]`` or by settling), then drive a virtual
mass (hydraulic natural frequency of the model actuator ≈ 4 Hz) through a valve step of ``--valve-step``. Printed side
by side: holding force and pressures, speed and loaded-chamber pressure while moving (mean over the second half of the
step), and the time to 63 % of that speed. Flagged: a reversed sign (a positive command must extend the cylinder / turn
the motor towards +angle), and an implausible scale (holding force, pressure or speed off by 10× or more), an FMU that
does not come to rest against the load.

The reference cylinder FMU is built first (``hydraulics.fmus.build``; nothing is rebuilt when it is up to date)
where a mapping names it at its default place, ``hydraulics/fmus/build/``.

Exit code 0: every function passes; 1: flags (listed); 2: bad input (one ``error:`` line).
"""

from __future__ import annotations

import math
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from infra import cli

from ..actuator import HydraulicActuator, ModelCylinderActuator, ModelMotorActuator
from ..components import CylinderConfig, MotorConfig, SupplyConfig
from ..fmus.build import BuildError, build_fmu, fmu_filename
from ..sizing import SizedDrive
from .actuator import FmuActuator
from .errors import FmuError
from .mapping import FmuMapping, load_machine_mapping
from .reference import REFERENCE_MAPPING, reference_cylinder_parameters
from .validate import validate_machine_mapping

__all__ = ["StepResult", "FunctionCheck", "check_function", "main"]

SCALE_LIMIT = 10.0
_NATURAL_FREQUENCY_HZ = 4.0
_BULK_MODULUS_PA = 1.0e9  # effective (oil + hoses), only to size the virtual mass


@dataclass(frozen=True)
class StepResult:
    """One actuator through the check (SI: m/s | rad/s, N | N·m, Pa, s)."""

    holding_force: float
    holding_pressure_a_pa: float | None
    holding_pressure_b_pa: float | None
    speed: float
    loaded_pressure_pa: float | None  # max(p_A, p_B) while moving
    rise_time_s: float | None  # to 63 % of ``speed``
    settle: str  # how it came to rest


@dataclass
class FunctionCheck:
    """The check of one function: the FMU beside the model actuator, and the flags raised."""

    function: str
    label: str
    rotary: bool
    load: float
    position: float
    valve_step: float
    fmu: StepResult
    model: StepResult
    flags: list[str] = field(default_factory=list)


def _virtual_mass(cfg: CylinderConfig | MotorConfig, position: float) -> float:
    """Mass (kg) or inertia (kg·m²) putting the model actuator's oil column at ≈ 4 Hz."""
    if isinstance(cfg, CylinderConfig):
        va = cfg.hose_volume_a_m3 + cfg.area_a_m2 * position
        vb = cfg.hose_volume_b_m3 + cfg.area_b_m2 * (cfg.stroke_m - position)
        k = _BULK_MODULUS_PA * (cfg.area_a_m2 ** 2 / va + cfg.area_b_m2 ** 2 / vb)
    else:
        half = 0.5 * cfg.motor_volume_m3
        d = cfg.gear_ratio * cfg.displacement_m3_rad
        k = _BULK_MODULUS_PA * d * d * (1.0 / (cfg.hose_volume_a_m3 + half) + 1.0 / (cfg.hose_volume_b_m3 + half))
    return k / (2.0 * math.pi * _NATURAL_FREQUENCY_HZ) ** 2


def _drive(act: HydraulicActuator, load: float, position: float, mass: float, valve_step: float, dt: float,
           duration_s: float, settle: str) -> StepResult:
    """Valve step of ``valve_step`` from rest: m·a = F − load, explicit coupling with step ``dt``."""
    out = act.step(0.0, position, 0.0, dt)
    hold_f, hold_a, hold_b = out.force, out.pressure_a_pa, out.pressure_b_pa
    s, v, speeds, loaded = position, 0.0, [], []
    n = int(round(duration_s / dt))
    for _ in range(n):
        out = act.step(valve_step, s, v, dt)
        v += (out.force - load) / mass * dt
        s += v * dt
        speeds.append(v)
        if math.isfinite(out.pressure_a_pa) and math.isfinite(out.pressure_b_pa):
            loaded.append(max(out.pressure_a_pa, out.pressure_b_pa))
    half = speeds[n // 2:]
    speed = sum(half) / len(half)
    rise = next(((k + 1) * dt for k, x in enumerate(speeds) if speed != 0 and x / speed >= 0.63), None)

    def fin(x):
        return x if x is not None and math.isfinite(x) else None

    return StepResult(hold_f, fin(hold_a), fin(hold_b), speed,
                      sum(loaded[n // 2:]) / len(loaded[n // 2:]) if len(loaded) == n else None, rise, settle)


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0 or not (math.isfinite(a) and math.isfinite(b)):
        return None
    return abs(a) / abs(b)


def check_function(name: str, mapping: FmuMapping, model_description, drives: Mapping[str, SizedDrive],
                   supply: SupplyConfig, load_fraction: float = 0.5, valve_step: float = 0.4, dt: float = 1e-3,
                   duration_s: float = 0.8) -> FunctionCheck:
    """Run the check of function ``name`` (see module docstring) against ``drives[name]`` on ``supply``."""
    row, cfg = drives[name].row, drives[name].config
    rotary = isinstance(cfg, MotorConfig)
    load = load_fraction * row.required_force
    position = 0.0 if rotary else 0.5 * cfg.stroke_m
    model = ModelMotorActuator(cfg, supply) if rotary else ModelCylinderActuator(cfg, supply)
    model.reset(model.equilibrium_state(load, position))
    mass = _virtual_mass(cfg, position)
    model_result = _drive(model, load, position, mass, valve_step, dt, duration_s, "equilibrium")
    params = None
    if mapping.sizing == "host":
        params = reference_cylinder_parameters(cfg, supply)
        mapping = replace(mapping, geometry={"bore_m": cfg.bore_m, "rod_m": cfg.rod_m})
    with FmuActuator(mapping, parameters=params, instance_name=f"{name}_check",
                     model_description=model_description) as fmu:
        fmu.supply_pressure_pa = supply.system_pressure_pa
        fmu.tank_pressure_pa = supply.tank_pressure_pa
        settled = fmu.initialize_at_rest(load, position)
        how = ("equilibrium from [state]" if settled is None else
               f"settled in {settled.settle_time_s:.3g} s, residual {settled.residual:.3g} "
               f"{'N·m' if rotary else 'N'}")
        fmu_result = _drive(fmu, load, position, mass, valve_step, dt, duration_s, how)
        label = fmu.label
    check = FunctionCheck(name, label, rotary, load, position, valve_step, fmu_result, model_result)
    f, m = fmu_result, model_result
    if settled is not None and not settled.converged:
        check.flags.append(f"no rest against the load: residual {settled.residual:.4g} after "
                           f"{settled.settle_time_s:.3g} s of settling")
    if m.speed != 0 and f.speed * math.copysign(1.0, valve_step) <= 0:
        check.flags.append(f"reversed sign: command {valve_step:+g} moves the FMU at {f.speed:+.4g} "
                           f"{'rad/s' if rotary else 'm/s'} (the model at {m.speed:+.4g})")
    for what, a, b in (("holding force", f.holding_force, m.holding_force),
                       ("loaded-chamber pressure", f.loaded_pressure_pa, m.loaded_pressure_pa),
                       ("speed", f.speed, m.speed)):
        r = _ratio(a, b)
        if r is not None and (r >= SCALE_LIMIT or r <= 1.0 / SCALE_LIMIT):
            check.flags.append(f"implausible scale: {what} {r:.3g}× the model's (check the units in the mapping)")
    return check


def _fmt(value: float | None, unit: str, scale: float = 1.0, digits: int = 4) -> str:
    return "—" if value is None else f"{value / scale:.{digits}g} {unit}"


def report(check: FunctionCheck) -> str:
    """The side-by-side table of one function."""
    f, m, rot = check.fmu, check.model, check.rotary
    force_u, force_s = ("kN·m", 1e3) if rot else ("kN", 1e3)
    speed_u = "rad/s" if rot else "m/s"
    where = f"angle {check.position:.3g} rad" if rot else f"stroke {check.position:.3g} m"
    rows = [
        ("holding force", _fmt(f.holding_force, force_u, force_s), _fmt(m.holding_force, force_u, force_s),
         _ratio(f.holding_force, m.holding_force)),
        ("holding p_A", _fmt(f.holding_pressure_a_pa, "MPa", 1e6), _fmt(m.holding_pressure_a_pa, "MPa", 1e6),
         _ratio(f.holding_pressure_a_pa, m.holding_pressure_a_pa)),
        ("holding p_B", _fmt(f.holding_pressure_b_pa, "MPa", 1e6), _fmt(m.holding_pressure_b_pa, "MPa", 1e6),
         _ratio(f.holding_pressure_b_pa, m.holding_pressure_b_pa)),
        ("speed", _fmt(f.speed, speed_u), _fmt(m.speed, speed_u), _ratio(f.speed, m.speed)),
        ("loaded p (moving)", _fmt(f.loaded_pressure_pa, "MPa", 1e6), _fmt(m.loaded_pressure_pa, "MPa", 1e6),
         _ratio(f.loaded_pressure_pa, m.loaded_pressure_pa)),
        ("time to 63 %", _fmt(f.rise_time_s, "ms", 1e-3, 3), _fmt(m.rise_time_s, "ms", 1e-3, 3),
         _ratio(f.rise_time_s, m.rise_time_s)),
    ]
    lines = [f"{check.function}: {check.label} beside the model actuator (load {check.load / force_s:.4g} {force_u} "
             f"at {where}, valve step {check.valve_step:+g})",
             f"  {'':20s} {'FMU':>16s} {'model':>16s} {'FMU/model':>10s}"]
    for name, a, b, r in rows:
        lines.append(f"  {name:20s} {a:>16s} {b:>16s} {'—' if r is None else f'{r:.3g}':>10s}")
    lines.append(f"  FMU at rest: {f.settle}")
    lines += [f"  FLAG {flag}" for flag in check.flags] or ["  ok"]
    return "\n".join(lines)


def _build_reference(machine) -> None:
    """Build the reference cylinder FMU where the mapping names it at its default place (idempotent)."""
    default = (REFERENCE_MAPPING.parent / "build").resolve()
    for _, mapping in machine:
        path = mapping.fmu_path.resolve()
        if path.parent == default and path.name in (fmu_filename(2), fmu_filename(3)):
            build_fmu(default, fmi_version=2 if path.name == fmu_filename(2) else 3)


def main(argv: list[str] | None, drives: Mapping[str, SizedDrive], supply: SupplyConfig,
         prog: str | None = None) -> int:
    """The ``check`` command line against the machine's sized ``drives`` on ``supply``."""
    ap = cli.ArgumentParser(prog=prog, description="Check hydraulic FMUs and their mapping.")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=cli.ArgumentParser)
    c = sub.add_parser("check", help="validate every FMU of MAP.toml, then a valve step per function beside the "
                                     "model actuator")
    c.add_argument("mapping", help="machine mapping ([functions.<name>] tables) or single-FMU mapping file")
    c.add_argument("--valve-step", type=cli.float_in(0.0, 1.0, low_open=True), default=0.4,
                   help="valve command of the step, in (0, 1]")
    c.add_argument("--load-fraction", type=cli.float_in(0.0, 1.0, low_open=True), default=0.5,
                   help="static load as a fraction of the function's worst-case load, in (0, 1]")
    try:
        args = ap.parse_args(argv)
        machine = load_machine_mapping(args.mapping)
        _build_reference(machine)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            validation = validate_machine_mapping(machine)
    except cli.UsageExit:  # the parser printed its one line
        return 2
    except (FmuError, BuildError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    print(f"{args.mapping}: {len(machine.functions)} function(s) validated: {', '.join(machine.functions)}")
    flagged = []
    for name, mapping in machine:
        print()
        try:
            check = check_function(name, mapping, validation.model_descriptions[name], drives, supply,
                                   args.load_fraction, args.valve_step)
        except FmuError as exc:  # the FMU failed while running: a flag of this function
            print(f"{name}: FLAG the FMU failed during the check: {' '.join(str(exc).split())}")
            flagged.append(name)
            continue
        print(report(check))
        if check.flags:
            flagged.append(name)
    print()
    print(f"flags in {', '.join(flagged)}" if flagged else "all functions pass")
    return 1 if flagged else 0
