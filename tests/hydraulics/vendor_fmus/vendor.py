"""Vendor-style hydraulic test FMUs: stand-ins for third-party models with their own names and units, built with
the C compiler at test time (not part of the product).

* ``cylinder``: FMI 2.0 cylinder (vendor_cylinder.h) in %, mm, mm/s, kN, bar, l/min, ms, dotted names, start
  pressures as parameters, a supply-flow output, port relief, no end stops; units from ``<UnitDefinitions>``
  (``BaseUnit``), from a ``declaredType`` (chamber pressures), one by name only (``l/(min.bar)``) and one
  variable without a unit (``port_A.flow_l_min``);
* ``cylinder_fmi3``: the same model as FMI 3.0;
* ``cylinder_basic``: the same model, FMI 2.0, without start-pressure parameters and without any unit declaration;
* ``motor``: FMI 2.0 motor with gearbox (vendor_motor.h) in mA, rad, rpm, N·m, bar, cm³/rev, l/min, kW.

Every cylinder has the test switches ``test.nan_at_s`` (its force output NaN from then on) and ``test.fail_at_s``
(its doStep fails in every step past it; built with ``defines={"VENDOR_FAIL_ONCE_MARKER": '"path"'}``, only once for
all instances together: in the first step past it of the first instance to get there).

The variable tables below generate ``modelDescription.xml`` and the C header ``vendor_vars.h`` (value references,
start values), so the two cannot drift apart. ``python tests/hydraulics/vendor_fmus/vendor.py`` builds them beside the
mapping files of this folder.
"""

from __future__ import annotations

import argparse
import hashlib
import pathlib
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass

from hydraulics._core.builder import CFLAGS, find_compiler

SRC = pathlib.Path(__file__).resolve().parent

# (name, causality, start, unit, declaredType); inputs, outputs, parameters. None: no unit declared.
CYLINDER = [
    ("cmd.valve_percent", "input", 0.0, "%", None),
    ("rod.position_mm", "input", 340.0, "mm", None),
    ("rod.velocity_mm_s", "input", 0.0, "mm/s", None),
    ("port_P.pressure_bar", "input", 200.0, None, "Pressure_bar"),
    ("rod.force_kN", "output", None, "kN", None),
    ("chamber_A.pressure_bar", "output", None, None, "Pressure_bar"),
    ("chamber_B.pressure_bar", "output", None, None, "Pressure_bar"),
    ("port_P.flow_l_min", "output", None, "l/min", None),
    ("port_A.flow_l_min", "output", None, None, None),
    ("spool.position_percent", "output", None, "%", None),
    ("geometry.bore_mm", "parameter", 80.0, "mm", None),
    ("geometry.rod_mm", "parameter", 50.0, "mm", None),
    ("geometry.stroke_mm", "parameter", 680.0, "mm", None),
    ("geometry.dead_volume_l", "parameter", 0.2, "l", None),
    ("valve.nominal_flow_l_min", "parameter", 40.0, "l/min", None),
    ("valve.nominal_dp_bar", "parameter", 35.0, None, "Pressure_bar"),
    ("valve.time_constant_ms", "parameter", 20.0, "ms", None),
    ("valve.laminar_dp_bar", "parameter", 0.5, None, "Pressure_bar"),
    ("oil.bulk_modulus_bar", "parameter", 12000.0, None, "Pressure_bar"),
    ("port_T.pressure_bar", "parameter", 1.0, None, "Pressure_bar"),
    ("relief.port_pressure_bar", "parameter", 280.0, None, "Pressure_bar"),
    ("relief.flow_gain", "parameter", 2.0, "l/(min.bar)", None),
    ("friction.viscous_kNs_m", "parameter", 1.0, "kN.s/m", None),
    ("init.pressure_A_bar", "parameter", 10.0, None, "Pressure_bar"),
    ("init.pressure_B_bar", "parameter", 10.0, None, "Pressure_bar"),
    ("test.fail_at_s", "parameter", -1.0, "s", None),
    ("test.nan_at_s", "parameter", -1.0, "s", None),
]

MOTOR = [
    ("cmd.current_mA", "input", 0.0, "mA", None),
    ("shaft.angle_rad", "input", 0.0, "rad", None),
    ("shaft.speed_rpm", "input", 0.0, "rpm", None),
    ("shaft.torque_Nm", "output", None, "N.m", None),
    ("port_A.pressure_bar", "output", None, "bar", None),
    ("port_B.pressure_bar", "output", None, "bar", None),
    ("supply.flow_l_min", "output", None, "l/min", None),
    ("supply.power_kW", "output", None, "kW", None),
    ("motor.displacement_cm3_rev", "parameter", 400.0, "cm3/rev", None),
    ("motor.gear_ratio", "parameter", 12.0, "1", None),
    ("motor.line_volume_l", "parameter", 0.5, "l", None),
    ("motor.viscous_Nm_s_rad", "parameter", 50.0, "N.m.s/rad", None),
    ("valve.nominal_flow_l_min", "parameter", 15.0, "l/min", None),
    ("valve.nominal_dp_bar", "parameter", 35.0, "bar", None),
    ("valve.time_constant_ms", "parameter", 20.0, "ms", None),
    ("valve.laminar_dp_bar", "parameter", 0.5, "bar", None),
    ("oil.bulk_modulus_bar", "parameter", 12000.0, "bar", None),
    ("supply.pressure_bar", "parameter", 200.0, "bar", None),
    ("port_T.pressure_bar", "parameter", 1.0, "bar", None),
    ("relief.port_pressure_bar", "parameter", 250.0, "bar", None),
    ("relief.flow_gain", "parameter", 2.0, "l/(min.bar)", None),
    ("init.pressure_A_bar", "parameter", 20.0, "bar", None),
    ("init.pressure_B_bar", "parameter", 20.0, "bar", None),
    ("test.fail_at_s", "parameter", -1.0, "s", None),
]

#: <UnitDefinitions>: name -> BaseUnit attributes (None: the unit is defined without a BaseUnit)
UNITS = {
    "%": {"factor": 0.01}, "1": {}, "mm": {"m": 1, "factor": 1e-3}, "mm/s": {"m": 1, "s": -1, "factor": 1e-3},
    "kN": {"kg": 1, "m": 1, "s": -2, "factor": 1e3}, "bar": {"kg": 1, "m": -1, "s": -2, "factor": 1e5},
    "l/min": {"m": 3, "s": -1, "factor": 1e-3 / 60}, "l": {"m": 3, "factor": 1e-3}, "ms": {"s": 1, "factor": 1e-3},
    "s": {"s": 1}, "kN.s/m": {"kg": 1, "s": -1, "factor": 1e3}, "l/(min.bar)": None, "mA": {"A": 1, "factor": 1e-3},
    "rad": {"rad": 1}, "rpm": {"rad": 1, "s": -1, "factor": 0.10471975511965977}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "kW": {"kg": 1, "m": 2, "s": -3, "factor": 1e3}, "cm3/rev": {"m": 3, "rad": -1, "factor": 1.5915494309189535e-07},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}
TYPES = {"Pressure_bar": ("Pressure", "bar")}


@dataclass(frozen=True)
class Variant:
    model_identifier: str
    header: str
    fmi_version: int
    variables: tuple
    omit: tuple[str, ...] = ()
    declare_units: bool = True


VARIANTS = {
    "cylinder": Variant("vendor_cylinder", "vendor_cylinder.h", 2, tuple(CYLINDER)),
    "cylinder_fmi3": Variant("vendor_cylinder3", "vendor_cylinder.h", 3, tuple(CYLINDER)),
    "cylinder_basic": Variant("vendor_cylinder_basic", "vendor_cylinder.h", 2, tuple(CYLINDER),
                              omit=("init.pressure_A_bar", "init.pressure_B_bar"), declare_units=False),
    "motor": Variant("vendor_motor", "vendor_motor.h", 2, tuple(MOTOR)),
}


def _sources(v: Variant) -> list[pathlib.Path]:
    return [SRC / f"vendor_fmi{v.fmi_version}.c", SRC / v.header, SRC / "vendor_common.h"]


def _guid(v: Variant) -> str:
    h = hashlib.sha256(repr(v).encode())
    for p in _sources(v):
        h.update(p.read_bytes())
    d = h.hexdigest()
    return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def _c_name(name: str) -> str:
    return name.replace(".", "_").upper()


def vars_header(v: Variant) -> str:
    rows = ["/* generated by tests/hydraulics/vendor_fmus/vendor.py */", "#ifndef VENDOR_VARS_H",
            "#define VENDOR_VARS_H", f'#define VENDOR_GUID "{_guid(v)}"', f"#define NV {len(v.variables)}"]
    rows += [f"#define VR_{_c_name(n)} {i}" for i, (n, *_) in enumerate(v.variables)]
    starts = ", ".join(repr(float(s or 0.0)) for _, _, s, _, _ in v.variables)
    rows.append("static const double START[NV] = {" + starts + "};")
    codes = {"input": "0", "output": "1", "parameter": "2"}
    rows.append("static const signed char CAUSALITY[NV] = {" + ", ".join(codes[c] for _, c, *_ in v.variables) + "};")
    rows.append("static const char *const NAMES[NV] = {" + ", ".join(f'"{n}"' for n, *_ in v.variables) + "};")
    return "\n".join(rows + ["#endif", ""])


def _unit_definitions(v: Variant) -> str:
    used = {u for _, _, _, u, t in v.variables if u} | {TYPES[t][1] for _, _, _, _, t in v.variables if t}
    rows = []
    for name in sorted(used):
        base = UNITS[name]
        if base is None:
            rows.append(f'    <Unit name="{name}"/>')
        else:
            attrs = " ".join(f'{k}="{val!r}"' if k in ("factor", "offset") else f'{k}="{val}"'
                             for k, val in base.items())
            rows.append(f'    <Unit name="{name}"><BaseUnit {attrs}/></Unit>')
    return "  <UnitDefinitions>\n" + "\n".join(rows) + "\n  </UnitDefinitions>\n"


def model_description(v: Variant) -> str:
    listed = [(vr, row) for vr, row in enumerate(v.variables) if row[0] not in v.omit]
    units, types = v.declare_units, v.declare_units and any(r[4] for _, r in listed)
    unit_defs = _unit_definitions(v) if units else ""
    if v.fmi_version == 2:
        tdefs = ("  <TypeDefinitions>\n" + "".join(f'    <SimpleType name="{n}"><Real quantity="{q}" unit="{u}"/>'
                                                   f'</SimpleType>\n' for n, (q, u) in TYPES.items())
                 + "  </TypeDefinitions>\n") if types else ""
        rows, outputs = [], []
        for pos, (vr, (name, caus, start, unit, dtype)) in enumerate(listed, 1):
            real = []
            if units and dtype:
                real.append(f'declaredType="{dtype}"')
            if units and unit:
                real.append(f'unit="{unit}"')
            if caus == "output":
                attrs, outputs = 'causality="output" variability="continuous" initial="calculated"', outputs + [pos]
            elif caus == "input":
                attrs, real = 'causality="input" variability="continuous"', real + [f'start="{start!r}"']
            else:
                attrs, real = 'causality="parameter" variability="fixed" initial="exact"', real + [f'start="{start!r}"']
            real_attrs = "".join(" " + r for r in real)
            rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" {attrs}><Real{real_attrs}/>'
                        '</ScalarVariable>')
        unknowns = "\n".join(f'      <Unknown index="{k}"/>' for k in outputs)
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
                f'modelName="{v.model_identifier}" guid="{_guid(v)}" generationTool="vendor test FMU" '
                f'variableNamingConvention="structured" numberOfEventIndicators="0">\n'
                f'  <CoSimulation modelIdentifier="{v.model_identifier}" canHandleVariableCommunicationStepSize="true"'
                f' canNotUseMemoryManagementFunctions="true"/>\n{unit_defs}{tdefs}'
                f'  <ModelVariables>\n' + "\n".join(rows) + "\n  </ModelVariables>\n  <ModelStructure>\n"
                f"    <Outputs>\n{unknowns}\n    </Outputs>\n"
                f"    <InitialUnknowns>\n{unknowns}\n    </InitialUnknowns>\n"
                "  </ModelStructure>\n</fmiModelDescription>\n")
    tdefs = ("  <TypeDefinitions>\n"
             + "".join(f'    <Float64Type name="{n}" quantity="{q}" unit="{u}"/>\n' for n, (q, u) in TYPES.items())
             + "  </TypeDefinitions>\n") if types else ""
    rows, outputs = [], []
    for vr, (name, caus, start, unit, dtype) in listed:
        attrs = [f'name="{name}"', f'valueReference="{vr}"']
        if units and dtype:
            attrs.append(f'declaredType="{dtype}"')
        if units and unit:
            attrs.append(f'unit="{unit}"')
        if caus == "output":
            attrs.append('causality="output" variability="continuous" initial="calculated"')
            outputs.append(vr)
        elif caus == "input":
            attrs.append(f'causality="input" variability="continuous" start="{start!r}"')
        else:
            attrs.append(f'causality="parameter" variability="fixed" initial="exact" start="{start!r}"')
        rows.append(f'    <Float64 {" ".join(attrs)}/>')
    rows.append(f'    <Float64 name="time" valueReference="{len(v.variables)}" causality="independent" '
                'variability="continuous"/>')
    structure = "\n".join([f'    <Output valueReference="{k}"/>' for k in outputs]
                          + [f'    <InitialUnknown valueReference="{k}"/>' for k in outputs])
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" '
            f'modelName="{v.model_identifier}" instantiationToken="{_guid(v)}" generationTool="vendor test FMU" '
            f'variableNamingConvention="structured">\n'
            f'  <CoSimulation modelIdentifier="{v.model_identifier}" canHandleVariableCommunicationStepSize="true" '
            f'hasEventMode="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"/>\n'
            f'{unit_defs}{tdefs}  <ModelVariables>\n' + "\n".join(rows) + "\n  </ModelVariables>\n"
            f"  <ModelStructure>\n{structure}\n  </ModelStructure>\n</fmiModelDescription>\n")


class CompilerMissing(RuntimeError):
    """No C compiler on this machine."""


def build(variant: str, out_dir: pathlib.Path, defines: dict[str, str] | None = None) -> pathlib.Path:
    """Compile and zip ``VARIANTS[variant]`` into ``out_dir``; returns the FMU path. ``defines``: C macros of the
    build (name → value, passed as ``-Dname=value``), e.g. ``VENDOR_FAIL_ONCE_MARKER`` (a C string literal: the
    marker file that makes the cylinder's ``test.fail_at_s`` switch fire once, vendor_cylinder.h)."""
    v = VARIANTS[variant]
    cc = find_compiler()
    if cc is None:
        raise CompilerMissing("no C compiler (gcc/cc or $CC) to build the vendor test FMUs")
    plat = "linux64" if v.fmi_version == 2 else "x86_64-linux"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / "vendor_vars.h").write_text(vars_header(v))
        so = tmp / f"{v.model_identifier}.so"
        cmd = [cc, *CFLAGS, "-fvisibility=hidden", "-Wno-unused-parameter", "-Wno-unused-function",
               f'-DVENDOR_MODEL_HEADER="{v.header}"', *(f"-D{k}={val}" for k, val in (defines or {}).items()),
               f"-I{tmp}", f"-I{SRC}", str(_sources(v)[0]), "-o", str(so), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"building the {variant} test FMU failed ({' '.join(cmd)}):\n{res.stderr}")
        fmu = out_dir / f"{v.model_identifier}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(v))
            z.write(so, f"binaries/{plat}/{v.model_identifier}.so")
    return fmu


def main(argv: list[str] | None = None) -> int:
    """``python tests/hydraulics/vendor_fmus/vendor.py [--out DIR]``: build every variant (default: beside the
    mapping files in this folder, where ``machine_boom_lift.toml`` and the other mappings look for them)."""
    parser = argparse.ArgumentParser(description="Build the vendor-style test FMUs.")
    parser.add_argument("--out", type=pathlib.Path, default=SRC, help="folder for the .fmu files")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        for variant in VARIANTS:
            print(build(variant, args.out))
    except CompilerMissing as exc:
        raise SystemExit(f"error: {exc}") from None
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
