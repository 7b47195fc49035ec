"""Build the reference hydraulic-cylinder co-simulation FMU (FMI 2.0 or 3.0) with gcc.

Usage::

    python -m hydraulics.fmus.build --out DIR                   # FMI 2.0: DIR/hydraulic_cylinder.fmu
    python -m hydraulics.fmus.build --out DIR --fmi-version 3   # FMI 3.0: DIR/hydraulic_cylinder_fmi3.fmu

Both FMUs compile the hydraulic core (``hydraulics/_core/core.c``, the one
implementation of the model) and its mapping onto the FMU variables
(``hydraulic_cylinder/cylinder_instance.h``) with their own FMI entry points
(``hydraulic_cylinder.c`` for FMI 2.0, ``hydraulic_cylinder_fmi3.c`` for
FMI 3.0); the variable names and value references are identical, so one
mapping file serves both.  The FMU's ``sources/`` folder holds every file it
was compiled from.

The variable table ``VARIABLES`` below is the single source of truth: it
generates ``modelDescription.xml`` and the C header ``variables.h`` (value
references and start values), so the C code and the XML cannot drift apart.
The build is idempotent: if DIR already holds an FMU built from the same
sources (hash in the GUID / instantiationToken), nothing is recompiled.
"""

from __future__ import annotations

import argparse
import hashlib
import pathlib
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile

from .._core.binding import CORE_HEADER, CORE_SOURCE
from ..components import EndStopConfig, FluidConfig, FrictionConfig, SupplyConfig, ValveConfig

SRC_DIR = pathlib.Path(__file__).resolve().parent / "hydraulic_cylinder"
MODEL_IDENTIFIER = "hydraulic_cylinder"
FMI_VERSIONS = (2, 3)
#: per FMI version: (FMU file name, entry-point C file, FMI declarations, binary folder)
_FLAVOURS = {
    2: ("hydraulic_cylinder.fmu", "hydraulic_cylinder.c", "fmi2_min.h", "linux64"),
    3: ("hydraulic_cylinder_fmi3.fmu", "hydraulic_cylinder_fmi3.c", "fmi3_min.h", "x86_64-linux"),
}
_COMMON_SOURCES = ("cylinder_instance.h",)

_fl, _fr, _es, _sp = FluidConfig(), FrictionConfig(), EndStopConfig(), SupplyConfig()
_va = ValveConfig(rated_flow_m3_s=50.0 / 60000.0)

# (name, causality, start, unit, description); inputs first, then outputs, then parameters.
VARIABLES: list[tuple[str, str, float | None, str, str]] = [
    ("valve_command", "input", 0.0, "1", "valve command u in [-1, 1]; > 0 opens P->A"),
    ("position_m", "input", 0.3, "m", "stroke s (0 = retracted)"),
    ("velocity_m_s", "input", 0.0, "m/s", "stroke rate ds/dt"),
    ("force_n", "output", None, "N", "rod force along +s: pA*AA - pB*AB - friction + end stop"),
    ("pressure_a_pa", "output", None, "Pa", "piston-side pressure (absolute)"),
    ("pressure_b_pa", "output", None, "Pa", "rod-side pressure (absolute)"),
    ("flow_a_m3_s", "output", None, "m3/s", "mean valve flow into chamber A over the step"),
    ("flow_b_m3_s", "output", None, "m3/s", "mean valve flow into chamber B over the step"),
    ("pump_pressure_pa", "output", None, "Pa", "load-sensing pump pressure"),
    ("pump_flow_m3_s", "output", None, "m3/s", "mean pump flow over the step"),
    ("pump_power_w", "output", None, "W", "mean pump power (p_P - p_T)*Q_P over the step"),
    ("spool_position", "output", None, "1", "spool position x_v"),
    ("spool_velocity_1_s", "output", None, "1/s", "spool velocity dx_v/dt"),
    ("bore_m", "parameter", 0.08, "m", "piston diameter"),
    ("rod_m", "parameter", 0.05, "m", "rod diameter"),
    ("stroke_m", "parameter", 0.6, "m", "stroke length"),
    ("hose_volume_a_m3", "parameter", 2.0e-4, "m3", "dead + hose volume A"),
    ("hose_volume_b_m3", "parameter", 2.0e-4, "m3", "dead + hose volume B"),
    ("internal_leakage_m3_s_pa", "parameter", 1.0e-14, "m3/(s.Pa)", "piston seal leakage"),
    ("load_holding_a", "parameter", 0.0, "1", "1: load-holding valve on A (no spool leakage)"),
    ("load_holding_b", "parameter", 0.0, "1", "1: load-holding valve on B"),
    ("oil_bulk_modulus_pa", "parameter", _fl.oil_bulk_modulus_pa, "Pa", "oil bulk modulus"),
    ("cylinder_bulk_modulus_pa", "parameter", _fl.cylinder_bulk_modulus_pa, "Pa", "cylinder wall modulus"),
    ("hose_bulk_modulus_pa", "parameter", _fl.hose_bulk_modulus_pa, "Pa", "hose modulus"),
    ("cavitation_floor_pa", "parameter", _fl.cavitation_floor_pa, "Pa", "pressure floor"),
    ("cavitation_transition_pa", "parameter", _fl.cavitation_transition_pa, "Pa", "air-release transition"),
    ("min_modulus_fraction", "parameter", _fl.min_modulus_fraction, "1", "bulk modulus fraction at floor"),
    ("rated_flow_m3_s", "parameter", _va.rated_flow_m3_s, "m3/s", "rated meter-in flow at full opening"),
    ("rated_pressure_drop_pa", "parameter", _va.rated_pressure_drop_pa, "Pa", "rated pressure drop"),
    ("meter_out_factor", "parameter", _va.meter_out_factor, "1", "C_out/C_in"),
    ("deadband", "parameter", _va.deadband, "1", "spool overlap"),
    ("spool_bandwidth_hz", "parameter", _va.spool_bandwidth_hz, "Hz", "spool natural frequency"),
    ("spool_damping", "parameter", _va.spool_damping, "1", "spool damping ratio"),
    ("laminar_transition_pa", "parameter", _va.laminar_transition_pa, "Pa", "laminar transition"),
    ("spool_leakage_m3_s_pa", "parameter", _va.spool_leakage_m3_s_pa, "m3/(s.Pa)", "spool leakage to tank"),
    ("friction_coulomb_n", "parameter", _fr.coulomb, "N", "Coulomb friction"),
    ("friction_static_n", "parameter", _fr.static, "N", "static friction"),
    ("friction_stribeck_velocity_m_s", "parameter", _fr.stribeck_velocity, "m/s", "Stribeck velocity"),
    ("friction_tanh_velocity_m_s", "parameter", _fr.tanh_velocity, "m/s", "tanh regularisation"),
    ("friction_viscous_n_s_m", "parameter", _fr.viscous, "N.s/m", "viscous friction"),
    ("end_stop_stiffness_n_m", "parameter", _es.stiffness, "N/m", "end stop stiffness"),
    ("end_stop_damping_n_s_m", "parameter", _es.damping, "N.s/m", "end stop damping"),
    ("end_stop_cushion_m", "parameter", _es.cushion_length, "m", "damping ramp length"),
    ("system_pressure_pa", "parameter", _sp.system_pressure_pa, "Pa", "system pressure"),
    ("relief_pressure_pa", "parameter", _sp.relief_pressure_pa, "Pa", "relief setting"),
    ("margin_pressure_pa", "parameter", _sp.margin_pressure_pa, "Pa", "LS margin"),
    ("pump_max_flow_m3_s", "parameter", _sp.max_flow_m3_s, "m3/s", "pump maximum flow"),
    ("tank_pressure_pa", "parameter", _sp.tank_pressure_pa, "Pa", "tank pressure"),
    ("max_substep_s", "parameter", 2.5e-4, "s", "maximum internal sub-step"),
    ("newton_iterations", "parameter", 2.0, "1", "Newton iterations per sub-step"),
    ("initial_pressure_a_pa", "parameter", 1.0e6, "Pa", "pressure A at initialization"),
    ("initial_pressure_b_pa", "parameter", 1.0e6, "Pa", "pressure B at initialization"),
    ("initial_spool_position", "parameter", 0.0, "1", "spool position at initialization"),
    ("initial_spool_velocity", "parameter", 0.0, "1/s", "spool velocity at initialization"),
]


def _check_version(fmi_version: int) -> int:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version must be one of {FMI_VERSIONS}, got {fmi_version!r}")
    return int(fmi_version)


def fmu_filename(fmi_version: int = 2) -> str:
    """File name of the built FMU: hydraulic_cylinder.fmu (FMI 2) / hydraulic_cylinder_fmi3.fmu (FMI 3)."""
    return _FLAVOURS[_check_version(fmi_version)][0]


def _sources(fmi_version: int = 2) -> list[pathlib.Path]:
    """Every file the FMU is compiled from: entry points, declarations, instance logic, the hydraulic core."""
    _, c_file, decl, _ = _FLAVOURS[_check_version(fmi_version)]
    return [SRC_DIR / c_file] + [SRC_DIR / n for n in sorted((decl,) + _COMMON_SOURCES)] + [CORE_SOURCE, CORE_HEADER]


def source_hash(fmi_version: int = 2) -> str:
    """Hash of the C sources, the variable table and the FMI version (defines the GUID/token)."""
    h = hashlib.sha256()
    if fmi_version != 2:
        h.update(f"fmi{fmi_version}".encode())
    for p in _sources(fmi_version):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(repr(VARIABLES).encode())
    return h.hexdigest()


def guid(fmi_version: int = 2) -> str:
    d = source_hash(fmi_version)
    return "{%s-%s-%s-%s-%s}" % (d[:8], d[8:12], d[12:16], d[16:20], d[20:32])


def _fmt(x: float) -> str:
    return repr(float(x))


def model_description_xml(fmi_version: int = 2) -> str:
    """modelDescription.xml (FMI 2.0 or 3.0) for the reference FMU."""
    if _check_version(fmi_version) == 3:
        return _model_description_xml3()
    rows = []
    outputs = []
    for i, (name, caus, start, unit, desc) in enumerate(VARIABLES):
        vr = i
        if caus == "input":
            attrs = f'causality="input" variability="continuous"'
            real = f'<Real start="{_fmt(start)}"/>'
        elif caus == "output":
            attrs = f'causality="output" variability="continuous" initial="calculated"'
            real = "<Real/>"
            outputs.append(i + 1)
        else:
            attrs = f'causality="parameter" variability="fixed" initial="exact"'
            real = f'<Real start="{_fmt(start)}"/>'
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" description="{desc} [{unit}]" '
                    f'{attrs}>\n      {real}\n    </ScalarVariable>')
    outs = "\n".join(f'      <Unknown index="{k}"/>' for k in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="hydraulic_cylinder" guid="{guid()}"
  description="Valve-controlled double-acting cylinder with LS supply (hydraulics library reference FMU)"
  generationTool="hydraulics.fmus.build" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"
    needsExecutionTool="false"/>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outs}
    </Outputs>
    <InitialUnknowns>
{outs}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def _model_description_xml3() -> str:
    """FMI 3.0 modelDescription.xml: same variables and value references as FMI 2.0, plus the
    independent variable ``time`` (value reference len(VARIABLES)) that FMI 3.0 requires."""
    rows = []
    outputs = []
    for vr, (name, caus, start, unit, desc) in enumerate(VARIABLES):
        head = f'    <Float64 name="{name}" valueReference="{vr}" description="{desc} [{unit}]"'
        if caus == "input":
            rows.append(f'{head} causality="input" variability="continuous" start="{_fmt(start)}"/>')
        elif caus == "output":
            rows.append(f'{head} causality="output" variability="continuous" initial="calculated"/>')
            outputs.append(vr)
        else:
            rows.append(f'{head} causality="parameter" variability="fixed" initial="exact" start="{_fmt(start)}"/>')
    rows.append(f'    <Float64 name="time" valueReference="{len(VARIABLES)}" description="simulation time [s]" '
                f'causality="independent" variability="continuous"/>')
    outs = "\n".join(f'    <Output valueReference="{k}"/>' for k in outputs)
    inits = "\n".join(f'    <InitialUnknown valueReference="{k}"/>' for k in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="hydraulic_cylinder" instantiationToken="{guid(3)}"
  description="Valve-controlled double-acting cylinder with LS supply (hydraulics library reference FMU, FMI 3.0)"
  generationTool="hydraulics.fmus.build" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true" needsExecutionTool="false"
    hasEventMode="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"/>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
{outs}
{inits}
  </ModelStructure>
</fmiModelDescription>
"""


def variables_header(fmi_version: int = 2) -> str:
    """C header with value references, start values and the GUID (FMI 3: instantiationToken)."""
    lines = ["/* generated by hydraulics/fmus/build.py -- do not edit */", "#ifndef HC_VARIABLES_H",
             "#define HC_VARIABLES_H", f'#define HC_GUID "{guid(fmi_version)}"', f"#define HC_NVARS {len(VARIABLES)}"]
    for i, (name, caus, start, _, _) in enumerate(VARIABLES):
        lines.append(f"#define VR_{name.upper()} {i}")
    starts = ", ".join(_fmt(s if s is not None else 0.0) for _, _, s, _, _ in VARIABLES)
    lines.append(f"static const double HC_START[HC_NVARS] = {{{starts}}};")
    lines.append("static const int HC_IS_INPUT[HC_NVARS] = {" +
                 ", ".join("1" if c == "input" else "0" for _, c, _, _, _ in VARIABLES) + "};")
    lines.append("static const int HC_IS_PARAM[HC_NVARS] = {" +
                 ", ".join("1" if c == "parameter" else "0" for _, c, _, _, _ in VARIABLES) + "};")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


class BuildError(RuntimeError):
    """gcc missing or compilation failed."""


def build_fmu(out_dir: str | pathlib.Path, force: bool = False, cc: str | None = None,
              fmi_version: int = 2) -> pathlib.Path:
    """Compile and zip the FMU into ``out_dir``; returns its path.

    ``fmi_version`` 2 (default) writes ``hydraulic_cylinder.fmu`` (FMI 2.0, binaries/linux64),
    3 writes ``hydraulic_cylinder_fmi3.fmu`` (FMI 3.0, binaries/x86_64-linux)."""
    fmu_name, c_file, _, plat = _FLAVOURS[_check_version(fmi_version)]
    if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise BuildError(f"the reference FMU is built for Linux x86_64 only (this is {sys.platform}/{platform.machine()})")
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = out_dir / fmu_name
    g = guid(fmi_version)
    if fmu.exists() and not force:
        try:
            with zipfile.ZipFile(fmu) as z:
                if g in z.read("modelDescription.xml").decode():
                    return fmu
        except (zipfile.BadZipFile, KeyError):
            pass
    cc = cc or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise BuildError("no C compiler found (gcc/cc) to build the reference FMU")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        gen = tmp / "gen"
        gen.mkdir()
        (gen / "variables.h").write_text(variables_header(fmi_version))
        so = tmp / f"{MODEL_IDENTIFIER}.so"
        cmd = [cc, "-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
               "-Wno-unused-parameter", f"-I{gen}", f"-I{SRC_DIR}", f"-I{CORE_SOURCE.parent}",
               str(SRC_DIR / c_file),
               "-o", str(so), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise BuildError(f"gcc failed ({' '.join(cmd)}):\n{res.stderr}")
        tmp_fmu = tmp / fmu.name
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description_xml(fmi_version))
            z.write(so, f"binaries/{plat}/{MODEL_IDENTIFIER}.so")
            for p in _sources(fmi_version):
                z.write(p, f"sources/{p.name}")
            z.writestr("sources/variables.h", variables_header(fmi_version))
        shutil.move(str(tmp_fmu), fmu)
    return fmu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "build"), help="output folder")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                    help="FMI version: 2 -> hydraulic_cylinder.fmu, 3 -> hydraulic_cylinder_fmi3.fmu")
    args = ap.parse_args(argv)
    path = build_fmu(args.out, force=args.force, fmi_version=args.fmi_version)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
