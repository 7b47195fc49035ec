"""hydraulics.units: the unit table and parser, the FMU's declared units (FMI 2.0 and 3.0 through fmpy), and the
check of a mapping's unit against them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from fmpy import read_model_description
from test_fmu_vendor import vendor_dir  # noqa: F401 - the built vendor FMUs

from hydraulics.units import (
    DIMENSIONLESS,
    UNIT_TABLE,
    Unit,
    UnitError,
    check_unit,
    declared_unit,
    dimension_name,
    parse_unit,
)

PA = (1, -1, -2, 0, 0, 0, 0, 0)
FLOW = (0, 3, -1, 0, 0, 0, 0, 0)


@pytest.mark.parametrize("name,factor,dimension", [
    ("Pa", 1.0, PA), ("kPa", 1e3, PA), ("bar", 1e5, PA), ("MPa", 1e6, PA), ("psi", 6894.757293168361, PA),
    ("m3/s", 1.0, FLOW), ("l/min", 1e-3 / 60, FLOW), ("L/min", 1e-3 / 60, FLOW), ("cm3/s", 1e-6, FLOW),
    ("l", 1e-3, (0, 3, 0, 0, 0, 0, 0, 0)), ("cm³", 1e-6, (0, 3, 0, 0, 0, 0, 0, 0)),
    ("cm³/rev", 1e-6 / (2 * math.pi), (0, 3, 0, 0, 0, 0, 0, -1)), ("m³/rad", 1.0, (0, 3, 0, 0, 0, 0, 0, -1)),
    ("mm", 1e-3, (0, 1, 0, 0, 0, 0, 0, 0)), ("cm", 1e-2, (0, 1, 0, 0, 0, 0, 0, 0)),
    ("mm/s", 1e-3, (0, 1, -1, 0, 0, 0, 0, 0)), ("kN", 1e3, (1, 1, -2, 0, 0, 0, 0, 0)),
    ("N·m", 1.0, (1, 2, -2, 0, 0, 0, 0, 0)), ("N.m", 1.0, (1, 2, -2, 0, 0, 0, 0, 0)),
    ("Nm", 1.0, (1, 2, -2, 0, 0, 0, 0, 0)), ("kN·m", 1e3, (1, 2, -2, 0, 0, 0, 0, 0)),
    ("ms", 1e-3, (0, 0, 1, 0, 0, 0, 0, 0)), ("deg", math.pi / 180, (0, 0, 0, 0, 0, 0, 0, 1)),
    ("rpm", 2 * math.pi / 60, (0, 0, -1, 0, 0, 0, 0, 1)), ("deg/s", math.pi / 180, (0, 0, -1, 0, 0, 0, 0, 1)),
    ("kW", 1e3, (1, 2, -3, 0, 0, 0, 0, 0)), ("%", 0.01, DIMENSIONLESS), ("1", 1.0, DIMENSIONLESS),
    ("–", 1.0, DIMENSIONLESS), ("-", 1.0, DIMENSIONLESS),
    # products and quotients
    ("m3/(s.Pa)", 1.0, (-1, 4, 1, 0, 0, 0, 0, 0)), ("l/(min.bar)", 1e-3 / 60 / 1e5, (-1, 4, 1, 0, 0, 0, 0, 0)),
    ("N.s/m", 1.0, (1, 0, -1, 0, 0, 0, 0, 0)), ("kN.s/m", 1e3, (1, 0, -1, 0, 0, 0, 0, 0)),
    ("m.s-2", 1.0, (0, 1, -2, 0, 0, 0, 0, 0)), ("m^3/min", 1 / 60, FLOW), ("1/s", 1.0, (0, 0, -1, 0, 0, 0, 0, 0)),
    ("J/kg.K", 1.0, (0, 2, -2, 0, -1, 0, 0, 0)),
])
def test_parse_factor_and_dimension(name, factor, dimension):
    u = parse_unit(name)
    assert u.factor == pytest.approx(factor, rel=1e-12) and u.dimension == dimension and u.offset == 0.0


def test_offsets_and_conversion():
    assert parse_unit("degC").to_si(20.0) == pytest.approx(293.15)
    assert parse_unit("barg").to_si(0.0) == pytest.approx(101325.0)  # gauge bar → absolute Pa
    assert parse_unit("barg").from_si(1.101325e6) == pytest.approx(10.0)
    assert parse_unit("l/min").from_si(1e-3) == pytest.approx(60.0)
    assert parse_unit("bar/s").offset == 0.0 and parse_unit("bar/s").factor == 1e5


@pytest.mark.parametrize("text,message", [
    ("furlong", "unknown unit 'furlong' in 'furlong' (known: %, -, 1, A,"),
    ("m/(s", "cannot read unit 'm/(s': missing ')'"),
    ("m//s", "cannot read unit 'm//s': unexpected '/'"),
    (3, "a unit must be a string, got 3"),
])
def test_unreadable_units(text, message):
    with pytest.raises(UnitError) as err:
        parse_unit(text)
    assert str(err.value).startswith(message)


def test_dimension_names():
    assert dimension_name(PA) == "pressure (Pa)"
    assert dimension_name(parse_unit("rpm").dimension) == "angular velocity (rad/s)"
    assert dimension_name(parse_unit("cm3/rev").dimension) == "displacement (m3/rad)"
    assert dimension_name(parse_unit("m3/(s.Pa)").dimension) == "kg-1.m4.s"


KN = parse_unit("kN")


@pytest.mark.parametrize("mapping,declared,expected,kw,message", [
    ("N", KN, None, {}, "outputs.force: mapping says 'N' but the FMU declares 'kN' (factor 1000): write unit = \"kN\""),
    (None, KN, KN.dimension, {}, "outputs.force: mapping gives no unit (SI: 'N') but the FMU declares 'kN' "
                                 "(factor 1000): write unit = \"kN\""),
    ("bar", KN, KN.dimension, {}, "outputs.force: mapping says 'bar', a pressure (Pa), but the host exchanges a "
                                  "force (N) here"),
    ("kN", parse_unit("bar"), KN.dimension, {}, "outputs.force: the FMU declares 'bar', a pressure (Pa), but the "
                                                "host exchanges a force (N) here: map a variable of that quantity"),
    ("MPa", parse_unit("bar"), None, {}, "outputs.force: mapping says 'MPa' but the FMU declares 'bar' (factor "
                                         "100000): write unit = \"bar\""),
    (None, KN, KN.dimension, {"scale": -1.0}, "outputs.force: mapping says scale = -1 but the FMU declares 'kN' "
                                              "(factor 1000): write scale = -1000"),
    (None, Unit("kilonewton", KN.dimension, 1e3), KN.dimension, {},
     "outputs.force: mapping gives no unit (SI: 'N') but the FMU declares 'kilonewton' (factor 1000): write scale = "
     "1000"),
    ("N", parse_unit("barg"), None, {}, "outputs.force: mapping says 'N' but the FMU declares 'barg', a pressure "
                                        "(Pa): write unit = \"barg\""),
])
def test_check_unit_refusals(mapping, declared, expected, kw, message):
    with pytest.raises(UnitError) as err:
        check_unit("outputs.force", mapping, declared, expected, **kw)
    assert str(err.value) == message


def test_check_unit_accepts():
    assert check_unit("outputs.force", "kN", KN, KN.dimension).factor == 1e3
    assert check_unit("outputs.force", "kN", None, KN.dimension).factor == 1e3  # nothing declared: mapping stands
    assert check_unit("outputs.force", None, KN, KN.dimension, scale=-1e3).factor == -1e3  # a sign flip
    # rad counts as dimensionless (SI): an rpm the FMU defines without the rad exponent is the same unit
    rpm_no_rad = Unit("rpm", (0, 0, -1, 0, 0, 0, 0, 0), 2 * math.pi / 60)
    assert check_unit("inputs.velocity", "rpm", rpm_no_rad, parse_unit("rad/s").dimension).name == "rpm"
    # a command signal may be normalised from any quantity with an explicit scale (±10 V, ±20 mA)
    assert check_unit("inputs.valve_command", None, parse_unit("V"), DIMENSIONLESS, scale=0.1).factor == 0.1
    assert check_unit("inputs.valve_command", "%", parse_unit("%"), DIMENSIONLESS).factor == 0.01
    assert check_unit("parameters.x", None, parse_unit("m3/(s.Pa)"), None).factor == 1.0  # coherent SI
    with pytest.raises(UnitError, match="mapping says 'V', a voltage \\(V\\), but the host exchanges a dimensionless"):
        check_unit("inputs.valve_command", "V", parse_unit("V"), DIMENSIONLESS)


def test_declared_units_from_fmi2_and_fmi3(vendor_dir):  # noqa: F811
    """fmpy 0.3.32 exposes unitDefinitions (BaseUnit exponents, factor, offset), variable.unit and declaredType
    for both FMI versions; declared_unit reads all three ways and the defined-without-BaseUnit case by name."""
    for fmu in ("vendor_cylinder.fmu", "vendor_cylinder3.fmu"):
        md = read_model_description(str(vendor_dir / fmu), validate=True)
        var = {v.name: v for v in md.modelVariables}
        assert declared_unit(md, var["rod.force_kN"]) == Unit("kN", (1, 1, -2, 0, 0, 0, 0, 0), 1e3)  # BaseUnit
        assert var["chamber_A.pressure_bar"].unit is None and var["chamber_A.pressure_bar"].declaredType.unit == "bar"
        assert declared_unit(md, var["chamber_A.pressure_bar"]).factor == 1e5  # through the declaredType
        gain = declared_unit(md, var["relief.flow_gain"])  # <Unit name="l/(min.bar)"/>: no BaseUnit
        assert gain.factor == pytest.approx(1e-3 / 60 / 1e5) and gain.dimension == (-1, 4, 1, 0, 0, 0, 0, 0)
        assert declared_unit(md, var["port_A.flow_l_min"]) is None
        assert declared_unit(md, var["cmd.valve_percent"]).factor == 0.01
    md = read_model_description(str(vendor_dir / "vendor_motor.fmu"))
    var = {v.name: v for v in md.modelVariables}
    assert declared_unit(md, var["motor.displacement_cm3_rev"]).factor == pytest.approx(1e-6 / (2 * math.pi))
    assert declared_unit(md, var["shaft.speed_rpm"]).dimension == (0, 0, -1, 0, 0, 0, 0, 1)


def test_declared_unknown_name_without_base_unit():
    md = SimpleNamespace(unitDefinitions=[SimpleNamespace(name="furlong/fortnight", baseUnit=None)])
    var = SimpleNamespace(name="v", unit="furlong/fortnight", declaredType=None)
    with pytest.raises(UnitError, match="variable 'v': the FMU declares unit 'furlong/fortnight' without a "
                                        "<BaseUnit> definition, and it is not a known unit name"):
        declared_unit(md, var)


def test_table_names_parse_to_themselves():
    for name, unit in UNIT_TABLE.items():
        assert parse_unit(name) == unit
