"""Build the reference co-simulation FMUs (FMI 2.0 or 3.0) with gcc: the hydraulic cylinder and the whole circuit.

Usage::

    python -m hydraulics.fmus.build --out DIR                             # DIR/hydraulic_cylinder.fmu (FMI 2.0)
    python -m hydraulics.fmus.build --out DIR --fmi-version 3             # DIR/hydraulic_cylinder_fmi3.fmu

The circuit FMU is built for a given circuit (:func:`build_circuit_fmu`; the crane's: ``python -m fidelity.crane_fmu
build-circuit``).

Every FMU compiles the hydraulic core (``hydraulics/_core/core.c``, the one implementation of the model) and an
instance logic with the FMI entry points of ``hydraulic_cylinder/`` (``hydraulic_cylinder.c`` for FMI 2.0,
``hydraulic_cylinder_fmi3.c`` for FMI 3.0); the variable names and value references of the two versions are
identical.  The FMU's ``sources/`` folder holds every file it was compiled from.

* Cylinder (``hydraulic_cylinder/cylinder_instance.h``): one valve-controlled cylinder on its own pump; the
  variable table ``VARIABLES`` below generates ``modelDescription.xml`` and the C header ``variables.h``.
* Circuit (``hydraulic_circuit/circuit_instance.h``): the functions of a model circuit (the crane's six: slew,
  boom_lift, jib_tilt, telescope, rotator, grapple; :func:`fidelity.crane_drives.crane_model_circuit`) on one
  load-sensing pump, one call of the core's ``hc_circuit_step`` per step.  Its variable table is generated from the
  core's layout (:mod:`hydraulics.fmus.circuit_variables`), with that circuit's parameter rows and reset state as
  start values, and generates ``modelDescription.xml`` and ``circuit_variables.h``.

The build is idempotent: if DIR already holds an FMU built from the same sources and table (hash in the GUID /
instantiationToken), nothing is recompiled; a new FMU replaces the old one atomically (temporary file + rename in
DIR), so processes building at the same time never see a partial file.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import pathlib
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile

import numpy as np

from .._core.binding import CORE_HEADER, CORE_SOURCE, layout
from ..circuit import HydraulicCircuit
from ..components import CylinderConfig, EndStopConfig, FluidConfig, FrictionConfig, SupplyConfig, ValveConfig
from .circuit_variables import CIRCUIT_FIELDS, CircuitTable, circuit_table
from .circuit_variables import model_description_xml as circuit_model_description_xml
from .circuit_variables import variables_header as circuit_variables_header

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
_cy = CylinderConfig  # its class defaults: the core's sub-step and Newton iterations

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
    ("predicted_position_m", "output", None, "m",
     "stroke the last step assumed at its end (NaN before the first step): the displacement correction's reference"),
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
    ("max_substep_s", "parameter", _cy.max_substep_s, "s", "maximum internal sub-step"),
    ("newton_iterations", "parameter", float(_cy.newton_iterations), "1", "Newton iterations per sub-step"),
    ("initial_pressure_a_pa", "parameter", 1.0e6, "Pa", "pressure A at initialization"),
    ("initial_pressure_b_pa", "parameter", 1.0e6, "Pa", "pressure B at initialization"),
    ("initial_spool_position", "parameter", 0.0, "1", "spool position at initialization"),
    ("initial_spool_velocity", "parameter", 0.0, "1/s", "spool velocity at initialization"),
    ("initial_predicted_position_m", "parameter", math.nan, "m",
     "predicted stroke at initialization (NaN: none, no displacement correction at the first step)"),
]
#: SI base-unit exponents of the units in VARIABLES (declared in the modelDescription's UnitDefinitions)
UNIT_EXPONENTS: dict[str, dict[str, int]] = {
    "1": {}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m3": {"m": 3}, "m3/s": {"m": 3, "s": -1}, "W": {"kg": 1, "m": 2, "s": -3}, "1/s": {"s": -1}, "Hz": {"s": -1},
    "s": {"s": 1}, "m3/(s.Pa)": {"kg": -1, "m": 4, "s": 1}, "N.s/m": {"kg": 1, "s": -1}, "N/m": {"kg": 1, "s": -2},
}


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
    return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def _fmt(x: float) -> str:
    """A start value as xs:double (NaN as "NaN")."""
    return "NaN" if math.isnan(x) else repr(float(x))


def _c_fmt(x: float) -> str:
    """A start value as a C expression (NaN as NAN from math.h)."""
    return "NAN" if math.isnan(x) else repr(float(x))


def _unit_definitions() -> str:
    """<UnitDefinitions> of every unit in VARIABLES (SI: BaseUnit exponents, factor 1)."""
    rows = []
    for unit in sorted({u for _, _, _, u, _ in VARIABLES}):
        exps = " ".join(f'{k}="{e}"' for k, e in UNIT_EXPONENTS[unit].items())
        rows.append(f'    <Unit name="{unit}"><BaseUnit{" " + exps if exps else ""}/></Unit>')
    return "  <UnitDefinitions>\n" + "\n".join(rows) + "\n  </UnitDefinitions>"


def model_description_xml(fmi_version: int = 2) -> str:
    """modelDescription.xml (FMI 2.0 or 3.0) for the reference FMU."""
    if _check_version(fmi_version) == 3:
        return _model_description_xml3()
    rows = []
    outputs = []
    for i, (name, caus, start, unit, desc) in enumerate(VARIABLES):
        vr = i
        if caus == "input":
            attrs = 'causality="input" variability="continuous"'
            real = f'<Real unit="{unit}" start="{_fmt(start)}"/>'
        elif caus == "output":
            attrs = 'causality="output" variability="continuous" initial="calculated"'
            real = f'<Real unit="{unit}"/>'
            outputs.append(i + 1)
        else:
            attrs = 'causality="parameter" variability="fixed" initial="exact"'
            real = f'<Real unit="{unit}" start="{_fmt(start)}"/>'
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
{_unit_definitions()}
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
        head = f'    <Float64 name="{name}" valueReference="{vr}" description="{desc} [{unit}]" unit="{unit}"'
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
{_unit_definitions()}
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
    starts = ", ".join(_c_fmt(s if s is not None else 0.0) for _, _, s, _, _ in VARIABLES)
    lines.append(f"static const double HC_START[HC_NVARS] = {{{starts}}};")
    lines.append("static const int HC_IS_INPUT[HC_NVARS] = {" +
                 ", ".join("1" if c == "input" else "0" for _, c, _, _, _ in VARIABLES) + "};")
    lines.append("static const int HC_IS_PARAM[HC_NVARS] = {" +
                 ", ".join("1" if c == "parameter" else "0" for _, c, _, _, _ in VARIABLES) + "};")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


class BuildError(RuntimeError):
    """gcc missing or compilation failed."""


def _cached(fmu: pathlib.Path, guid_text: str) -> bool:
    """True if ``fmu`` exists and was built from the sources and table behind ``guid_text``."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return guid_text in z.read("modelDescription.xml").decode()
    except (OSError, zipfile.BadZipFile, KeyError):
        return False


def _compile_and_zip(fmu: pathlib.Path, c_file: pathlib.Path, include_dirs: list[pathlib.Path],
                     generated: dict[str, str], model_description: str, sources: list[pathlib.Path], plat: str,
                     model_identifier: str, cc: str | None) -> pathlib.Path:
    """Compile ``c_file`` (with the ``generated`` headers) into ``binaries/<plat>/<model_identifier>.so``, zip it
    with the model description and the sources, and rename the archive over ``fmu`` (same folder: atomic)."""
    if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise BuildError(f"the reference FMUs are built for Linux x86_64 only (this is {sys.platform}/"
                         f"{platform.machine()})")
    cc = cc or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise BuildError("no C compiler found (gcc/cc) to build the reference FMU")
    fmu.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        gen = tmp / "gen"
        gen.mkdir()
        for name, text in generated.items():
            (gen / name).write_text(text)
        so = tmp / f"{model_identifier}.so"
        cmd = [cc, "-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
               "-Wno-unused-parameter", f"-I{gen}", *(f"-I{d}" for d in include_dirs), str(c_file), "-o", str(so),
               "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise BuildError(f"gcc failed ({' '.join(cmd)}):\n{res.stderr}")
        fd, tmp_fmu = tempfile.mkstemp(dir=fmu.parent, prefix=f".{fmu.name}.", suffix=".tmp")
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description)
                z.write(so, f"binaries/{plat}/{model_identifier}.so")
                for p in sources:
                    z.write(p, f"sources/{p.name}")
                for name, text in generated.items():
                    z.writestr(f"sources/{name}", text)
            os.chmod(tmp_fmu, 0o644)
            os.replace(tmp_fmu, fmu)
        except BaseException:
            pathlib.Path(tmp_fmu).unlink(missing_ok=True)
            raise
    return fmu


def build_fmu(out_dir: str | pathlib.Path, force: bool = False, cc: str | None = None,
              fmi_version: int = 2) -> pathlib.Path:
    """Compile and zip the cylinder FMU into ``out_dir``; returns its path.

    ``fmi_version`` 2 (default) writes ``hydraulic_cylinder.fmu`` (FMI 2.0, binaries/linux64),
    3 writes ``hydraulic_cylinder_fmi3.fmu`` (FMI 3.0, binaries/x86_64-linux)."""
    fmu_name, c_file, _, plat = _FLAVOURS[_check_version(fmi_version)]
    fmu = pathlib.Path(out_dir) / fmu_name
    if not force and _cached(fmu, guid(fmi_version)):
        return fmu
    return _compile_and_zip(fmu, SRC_DIR / c_file, [SRC_DIR, CORE_SOURCE.parent],
                            {"variables.h": variables_header(fmi_version)}, model_description_xml(fmi_version),
                            _sources(fmi_version), plat, MODEL_IDENTIFIER, cc)


# ------------------------------------------------------------------------------------------------ circuit FMU

CIRCUIT_DIR = pathlib.Path(__file__).resolve().parent / "hydraulic_circuit"
CIRCUIT_IDENTIFIER = "hydraulic_circuit"
#: per FMI version: (FMU file name, entry-point C file, the cylinder FMU's entry points it includes, FMI declarations)
_CIRCUIT_FLAVOURS = {
    2: ("hydraulic_circuit.fmu", "hydraulic_circuit.c", "hydraulic_cylinder.c", "fmi2_min.h"),
    3: ("hydraulic_circuit_fmi3.fmu", "hydraulic_circuit_fmi3.c", "hydraulic_cylinder_fmi3.c", "fmi3_min.h"),
}


def circuit_fmu_filename(fmi_version: int = 2) -> str:
    """File name of the built circuit FMU: hydraulic_circuit.fmu (FMI 2) / hydraulic_circuit_fmi3.fmu (FMI 3)."""
    return _CIRCUIT_FLAVOURS[_check_version(fmi_version)][0]


def circuit_fmu_table(circuit: HydraulicCircuit) -> CircuitTable:
    """The circuit FMU's variable table: the core's layout with ``circuit``'s names, parameter rows, reset state and
    supply as start values."""
    core = circuit.core
    return circuit_table(layout(), circuit.names, core.params, np.stack(core.states),
                         {f: getattr(core.struct, f) for f in CIRCUIT_FIELDS})


def _circuit_sources(fmi_version: int) -> list[pathlib.Path]:
    """Every file the circuit FMU is compiled from."""
    _, c_file, entry, decl = _CIRCUIT_FLAVOURS[_check_version(fmi_version)]
    return [CIRCUIT_DIR / c_file, CIRCUIT_DIR / "circuit_instance.h", SRC_DIR / entry, SRC_DIR / decl, CORE_SOURCE,
            CORE_HEADER]


def circuit_guid(table: CircuitTable, fmi_version: int = 2) -> str:
    """GUID / instantiationToken of the circuit FMU: a hash of its sources, its variable table and the version."""
    h = hashlib.sha256(f"circuit-fmi{fmi_version}".encode())
    for p in _circuit_sources(fmi_version):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    h.update(repr(table).encode())
    d = h.hexdigest()
    return f"{{{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def build_circuit_fmu(out_dir: str | pathlib.Path, circuit: HydraulicCircuit, force: bool = False,
                      cc: str | None = None, fmi_version: int = 2) -> pathlib.Path:
    """Compile and zip the circuit FMU of ``circuit`` (:func:`circuit_fmu_table`) into ``out_dir``; returns its path
    (``hydraulic_circuit.fmu``, FMI 2.0,
    binaries/linux64, or ``hydraulic_circuit_fmi3.fmu``, FMI 3.0, binaries/x86_64-linux)."""
    fmu_name, c_file, _, _ = _CIRCUIT_FLAVOURS[_check_version(fmi_version)]
    plat = _FLAVOURS[fmi_version][3]
    fmu = pathlib.Path(out_dir) / fmu_name
    table = circuit_fmu_table(circuit)
    g = circuit_guid(table, fmi_version)
    if not force and _cached(fmu, g):
        return fmu
    return _compile_and_zip(fmu, CIRCUIT_DIR / c_file, [CIRCUIT_DIR, SRC_DIR, CORE_SOURCE.parent],
                            {"circuit_variables.h": circuit_variables_header(table, g)},
                            circuit_model_description_xml(table, g, CIRCUIT_IDENTIFIER, fmi_version),
                            _circuit_sources(fmi_version), plat, CIRCUIT_IDENTIFIER, cc)


def main(argv: list[str] | None = None, circuit: HydraulicCircuit | None = None,
         prog: str | None = None) -> int:
    """The build command line; ``circuit``: the model circuit whose circuit FMU ``--circuit`` builds (None: no
    ``--circuit`` option, the cylinder FMU only)."""
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "build"), help="output folder")
    if circuit is not None:
        ap.add_argument("--circuit", action="store_true",
                        help="build the circuit FMU (the crane's six functions on one pump) instead of the cylinder")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                    help="FMI version: 2 -> hydraulic_cylinder.fmu / hydraulic_circuit.fmu, "
                         "3 -> hydraulic_cylinder_fmi3.fmu / hydraulic_circuit_fmi3.fmu")
    args = ap.parse_args(argv)
    try:
        if getattr(args, "circuit", False):
            path = build_circuit_fmu(args.out, circuit, force=args.force, fmi_version=args.fmi_version)
        else:
            path = build_fmu(args.out, force=args.force, fmi_version=args.fmi_version)
    except (BuildError, OSError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
