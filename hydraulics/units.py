"""Units of the fluid-power quantities an FMU exchanges: a small table, a parser, and the check of a mapping's unit
against the unit an FMU declares.

A :class:`Unit` is a dimension (exponents of kg m s A K mol cd rad, the FMI ``<BaseUnit>`` basis) with a factor
and an offset: ``SI value = factor·value + offset`` (FMI's convention). :func:`parse_unit` reads the table's
names (``bar``, ``l/min``, ``cm³/rev``, ``kN·m``, ``rpm``, ``%`` …) and products/quotients of them with integer
exponents (``m3/(s.Pa)``, ``N.s/m``, ``l/(min.bar)``, ``m.s-2``; after a ``/`` everything up to the next ``/``
is the denominator, so ``J/kg.K`` is J/(kg·K)).

Radians are dimensionless, as in SI: two units that differ only in the ``rad`` exponent (``rad/s`` and ``1/s``)
compare equal when their factors agree; ``rev`` is 2π and ``deg`` π/180 of it.

:func:`declared_unit` reads a variable's unit from an fmpy model description (FMI 2.0 or 3.0: the variable's own
``unit`` or its ``declaredType``'s, defined by ``<UnitDefinitions>``/``<BaseUnit>``; a defined unit without a
``<BaseUnit>`` is read by its name). :func:`check_unit` compares the two and raises :class:`UnitError` with one
line naming the variable, both units and the fix.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = ["BASE_DIMENSIONS", "DIMENSIONLESS", "Unit", "UnitError", "UNIT_TABLE", "parse_unit", "si_unit",
           "dimension_name", "declared_unit", "check_unit", "same_dimension", "same_scale"]

#: The FMI ``<BaseUnit>`` exponents, in order.
BASE_DIMENSIONS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
Dimension = tuple[int, int, int, int, int, int, int, int]
DIMENSIONLESS: Dimension = (0, 0, 0, 0, 0, 0, 0, 0)
_RAD = BASE_DIMENSIONS.index("rad")
_REL_TOL = 1e-9


class UnitError(ValueError):
    """An unknown unit, or a mapping unit that does not match the FMU's (the message is one line with the fix)."""


def _dim(kg: int = 0, m: int = 0, s: int = 0, A: int = 0, K: int = 0, mol: int = 0, cd: int = 0,
         rad: int = 0) -> Dimension:
    return (kg, m, s, A, K, mol, cd, rad)


@dataclass(frozen=True)
class Unit:
    """A unit: ``SI = factor·value + offset`` in the SI unit of ``dimension`` (exponents of
    :data:`BASE_DIMENSIONS`)."""

    name: str
    dimension: Dimension
    factor: float
    offset: float = 0.0

    def to_si(self, value: float) -> float:
        return value * self.factor + self.offset

    def from_si(self, si_value: float) -> float:
        return (si_value - self.offset) / self.factor

    def _combine(self, other: Unit, sign: int, name: str) -> Unit:
        dim = tuple(a + sign * b for a, b in zip(self.dimension, other.dimension))
        factor = self.factor * other.factor if sign > 0 else self.factor / other.factor
        return Unit(name, dim, factor)

    def power(self, exponent: int, name: str) -> Unit:
        return Unit(name, tuple(exponent * d for d in self.dimension), self.factor ** exponent,
                    self.offset if exponent == 1 else 0.0)


_PA, _N, _FLOW, _VOL = _dim(kg=1, m=-1, s=-2), _dim(kg=1, m=1, s=-2), _dim(m=3, s=-1), _dim(m=3)
_TORQUE, _W = _dim(kg=1, m=2, s=-2), _dim(kg=1, m=2, s=-3)
_TWO_PI = 2.0 * math.pi

#: Named units (atoms of the parser and the names the mapping and the error messages use).
UNIT_TABLE: dict[str, Unit] = {u.name: u for u in (
    # dimensionless
    Unit("1", DIMENSIONLESS, 1.0), Unit("-", DIMENSIONLESS, 1.0), Unit("–", DIMENSIONLESS, 1.0),
    Unit("%", DIMENSIONLESS, 0.01),
    # pressure (absolute; barg: gauge, 1 atm above absolute)
    Unit("Pa", _PA, 1.0), Unit("kPa", _PA, 1e3), Unit("MPa", _PA, 1e6), Unit("bar", _PA, 1e5),
    Unit("mbar", _PA, 1e2), Unit("psi", _PA, 6894.757293168361), Unit("barg", _PA, 1e5, 101325.0),
    # volume, flow, displacement
    Unit("m3", _VOL, 1.0), Unit("l", _VOL, 1e-3), Unit("L", _VOL, 1e-3), Unit("ml", _VOL, 1e-6),
    Unit("mL", _VOL, 1e-6), Unit("cm3", _VOL, 1e-6),
    Unit("m3/s", _FLOW, 1.0), Unit("l/min", _FLOW, 1e-3 / 60.0), Unit("L/min", _FLOW, 1e-3 / 60.0),
    Unit("l/s", _FLOW, 1e-3), Unit("cm3/s", _FLOW, 1e-6),
    Unit("cm3/rev", _dim(m=3, rad=-1), 1e-6 / _TWO_PI), Unit("m3/rad", _dim(m=3, rad=-1), 1.0),
    # length, velocity, time
    Unit("m", _dim(m=1), 1.0), Unit("cm", _dim(m=1), 1e-2), Unit("mm", _dim(m=1), 1e-3),
    Unit("m/s", _dim(m=1, s=-1), 1.0), Unit("mm/s", _dim(m=1, s=-1), 1e-3), Unit("cm/s", _dim(m=1, s=-1), 1e-2),
    Unit("s", _dim(s=1), 1.0), Unit("ms", _dim(s=1), 1e-3), Unit("min", _dim(s=1), 60.0),
    Unit("h", _dim(s=1), 3600.0), Unit("Hz", _dim(s=-1), 1.0),
    # force, torque, energy, power
    Unit("N", _N, 1.0), Unit("kN", _N, 1e3), Unit("daN", _N, 10.0),
    Unit("N.m", _TORQUE, 1.0), Unit("N·m", _TORQUE, 1.0), Unit("Nm", _TORQUE, 1.0),
    Unit("kN.m", _TORQUE, 1e3), Unit("kN·m", _TORQUE, 1e3), Unit("kNm", _TORQUE, 1e3),
    Unit("J", _TORQUE, 1.0), Unit("kJ", _TORQUE, 1e3), Unit("W", _W, 1.0), Unit("kW", _W, 1e3),
    # angle, angular velocity
    Unit("rad", _dim(rad=1), 1.0), Unit("deg", _dim(rad=1), math.pi / 180.0), Unit("°", _dim(rad=1), math.pi / 180.0),
    Unit("rev", _dim(rad=1), _TWO_PI), Unit("rad/s", _dim(rad=1, s=-1), 1.0),
    Unit("deg/s", _dim(rad=1, s=-1), math.pi / 180.0), Unit("rpm", _dim(rad=1, s=-1), _TWO_PI / 60.0),
    # mass, current, voltage, temperature
    Unit("kg", _dim(kg=1), 1.0), Unit("g", _dim(kg=1), 1e-3), Unit("A", _dim(A=1), 1.0),
    Unit("mA", _dim(A=1), 1e-3), Unit("V", _dim(kg=1, m=2, s=-3, A=-1), 1.0),
    Unit("mV", _dim(kg=1, m=2, s=-3, A=-1), 1e-3), Unit("K", _dim(K=1), 1.0),
    Unit("degC", _dim(K=1), 1.0, 273.15), Unit("°C", _dim(K=1), 1.0, 273.15),
)}

#: The SI unit named in messages for a dimension.
_SI_NAMES: dict[Dimension, str] = {
    DIMENSIONLESS: "1", _PA: "Pa", _VOL: "m3", _FLOW: "m3/s", _dim(m=1): "m", _dim(m=1, s=-1): "m/s",
    _dim(s=1): "s", _N: "N", _TORQUE: "N·m", _W: "W", _dim(rad=1): "rad", _dim(rad=1, s=-1): "rad/s",
    _dim(s=-1): "1/s", _dim(m=3, rad=-1): "m3/rad", _dim(kg=1): "kg", _dim(A=1): "A", _dim(K=1): "K",
    _dim(kg=1, m=2, s=-3, A=-1): "V",
}
_QUANTITIES: dict[Dimension, str] = {
    DIMENSIONLESS: "dimensionless", _PA: "pressure", _VOL: "volume", _FLOW: "flow", _dim(m=1): "length",
    _dim(m=1, s=-1): "velocity", _dim(s=1): "time", _N: "force", _TORQUE: "torque", _W: "power",
    _dim(rad=1, s=-1): "angular velocity", _dim(s=-1): "rate", _dim(m=3, rad=-1): "displacement",
    _dim(kg=1): "mass", _dim(A=1): "current", _dim(K=1): "temperature", _dim(kg=1, m=2, s=-3, A=-1): "voltage",
}

_SUPERSCRIPTS = str.maketrans({"²": "2", "³": "3", "⁻": "-", "¹": "1"})
_TOKEN = re.compile(r"\s*(?:(?P<op>[/().·*])|(?P<atom>[A-Za-zµ°%]+|1)(?:\^?(?P<exp>[+-]?\d+))?)")


def _no_rad(dim: Dimension) -> Dimension:
    return dim[:_RAD] + (0,) + dim[_RAD + 1:]


def same_dimension(a: Dimension, b: Dimension) -> bool:
    """Equal dimensions, radians counted as dimensionless."""
    return _no_rad(a) == _no_rad(b)


def same_scale(a: Unit, b: Unit) -> bool:
    """Same factor and offset (relative tolerance 1e-9)."""
    return (math.isclose(a.factor, b.factor, rel_tol=_REL_TOL)
            and math.isclose(a.offset, b.offset, rel_tol=_REL_TOL, abs_tol=1e-12 * max(1.0, abs(a.offset))))


def si_unit(dimension: Dimension) -> Unit:
    """The coherent SI unit (factor 1) of ``dimension``."""
    name = _SI_NAMES.get(dimension) or _SI_NAMES.get(_no_rad(dimension)) or _format_dimension(dimension)
    return Unit(name, dimension, 1.0)


def _format_dimension(dim: Dimension) -> str:
    parts = [f"{b}{'' if e == 1 else e}" for b, e in zip(BASE_DIMENSIONS, dim) if e]
    return ".".join(parts) or "1"


def dimension_name(dim: Dimension) -> str:
    """'force (N)', 'pressure (Pa)', …; unnamed dimensions as base-unit exponents."""
    key = dim if dim in _QUANTITIES else _no_rad(dim)
    si = si_unit(dim).name
    return f"{_QUANTITIES[key]} ({si})" if key in _QUANTITIES else si


class _Parser:
    """Recursive descent over ``term ('/' term)*``, ``term = factor (('.'|'·'|'*') factor)*``,
    ``factor = atom[exponent] | '(' expression ')'``."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens: list[tuple[str, str, int]] = []
        s = text.translate(_SUPERSCRIPTS).strip()
        pos = 0
        while pos < len(s):
            m = _TOKEN.match(s, pos)
            if not m or m.end() == pos:
                raise UnitError(f"cannot read unit {text!r} at {s[pos:]!r}")
            if m.group("op"):
                self.tokens.append(("op", m.group("op"), 1))
            else:
                self.tokens.append(("atom", m.group("atom"), int(m.group("exp") or 1)))
            pos = m.end()
        self.i = 0

    def peek(self) -> tuple[str, str, int] | None:
        return self.tokens[self.i] if self.i < len(self.tokens) else None

    def expression(self) -> Unit:
        unit = self.term()
        while (t := self.peek()) is not None and t[1] == "/":
            self.i += 1
            unit = unit._combine(self.term(), -1, "")
        return unit

    def term(self) -> Unit:
        unit = self.factor()
        while (t := self.peek()) is not None and t[1] in ".·*":
            self.i += 1
            unit = unit._combine(self.factor(), +1, "")
        return unit

    def factor(self) -> Unit:
        t = self.peek()
        if t is None:
            raise UnitError(f"cannot read unit {self.text!r}: it ends early")
        self.i += 1
        if t[0] == "op":
            if t[1] != "(":
                raise UnitError(f"cannot read unit {self.text!r}: unexpected {t[1]!r}")
            unit = self.expression()
            if (c := self.peek()) is None or c[1] != ")":
                raise UnitError(f"cannot read unit {self.text!r}: missing ')'")
            self.i += 1
            return unit
        atom = UNIT_TABLE.get(t[1])
        if atom is None:
            raise UnitError(f"unknown unit {t[1]!r} in {self.text!r}")
        return atom.power(t[2], "")


def parse_unit(text: str) -> Unit:
    """The :class:`Unit` named by ``text`` (a table name, or a product/quotient of them); :class:`UnitError` if
    it cannot be read (the message lists the known names)."""
    if not isinstance(text, str):
        raise UnitError(f"a unit must be a string, got {text!r}")
    name = text.strip()
    if name in UNIT_TABLE:
        return UNIT_TABLE[name]
    if name == "":
        return Unit(text, DIMENSIONLESS, 1.0)
    try:
        parser = _Parser(name)
        unit = parser.expression()
        if parser.peek() is not None:
            raise UnitError(f"cannot read unit {text!r}: unexpected {parser.peek()[1]!r}")
    except UnitError as exc:
        raise UnitError(f"{exc} (known: {', '.join(sorted(UNIT_TABLE))}; products/quotients of them such as "
                        f"'m3/(s.Pa)')") from None
    if len(parser.tokens) == 1 and parser.tokens[0][2] == 1:  # a lone atom keeps its offset
        return Unit(text, unit.dimension, unit.factor, UNIT_TABLE[parser.tokens[0][1]].offset)
    return Unit(text, unit.dimension, unit.factor)


def declared_unit(model_description, variable) -> Unit | None:
    """The unit an FMU declares for ``variable`` (fmpy ``ModelVariable`` of ``model_description``, FMI 2.0 or 3.0),
    or None when it declares none. A unit with a ``<BaseUnit>`` is taken from it (exponents, factor, offset); a
    defined unit without one is read by its name (:class:`UnitError` if that name is not known)."""
    name = getattr(variable, "unit", None)
    declared_type = getattr(variable, "declaredType", None)
    if name is None and declared_type is not None:
        name = getattr(declared_type, "unit", None)
    if name is None:
        return None
    for definition in getattr(model_description, "unitDefinitions", None) or ():
        if definition.name == name and definition.baseUnit is not None:
            b = definition.baseUnit
            return Unit(name, tuple(int(getattr(b, k)) for k in BASE_DIMENSIONS), float(b.factor), float(b.offset))
    try:
        return parse_unit(name)
    except UnitError:
        raise UnitError(f"variable {variable.name!r}: the FMU declares unit {name!r} without a <BaseUnit> "
                        "definition, and it is not a known unit name") from None


def _fix(declared: Unit, negative: bool) -> str:
    """The mapping text that reads the declared unit."""
    try:
        readable = not negative and same_scale(parse_unit(declared.name), declared) and same_dimension(
            parse_unit(declared.name).dimension, declared.dimension)
    except UnitError:
        readable = False
    if readable:
        return f'write unit = "{declared.name}"'
    sign = "-" if negative else ""
    text = f"write scale = {sign}{declared.factor:.10g}"
    return text + (f", offset = {declared.offset:.10g}" if declared.offset else "")


def check_unit(variable: str, mapping_unit: str | None, declared: Unit | None, expected=None, *,
               scale: float | None = None, offset: float = 0.0) -> Unit:
    """The unit to convert ``variable`` with, after checking the mapping against the FMU.

    Args:
        variable: where the entry is in the mapping (``outputs.force``; the FMU's name may follow in brackets).
        mapping_unit: the mapping's ``unit`` word, or None (then ``scale``/``offset`` if given, else SI).
        declared: the FMU's unit (:func:`declared_unit`), None if it declares none: the mapping's word stands
            (the caller warns once for all such variables).
        expected: the SI dimension the host exchanges for this entry (None: any, e.g. an FMU parameter).
        scale, offset: an explicit conversion ``SI = FMU·scale + offset`` instead of a unit; its sign is the
            mapping's choice (only the magnitude is compared), and with a dimensionless ``expected`` (valve
            command, spool position) it may normalise any declared quantity (±10 V, mA, mm of spool travel).

    Raises :class:`UnitError` (one line: the variable, both units, the fix) when the mapping's unit is unknown,
    is not the quantity the host exchanges, or differs from the declared one in dimension or factor/offset."""
    if mapping_unit is not None and scale is not None:
        raise UnitError(f"{variable}: give either 'unit' or 'scale', not both")
    if mapping_unit is not None:
        try:
            unit = parse_unit(mapping_unit)
        except UnitError as exc:
            raise UnitError(f"{variable}: {exc}") from None
        said = f"mapping says {mapping_unit!r}"
    elif scale is not None:
        dim = expected if expected is not None else (declared.dimension if declared is not None else DIMENSIONLESS)
        unit = Unit(f"scale {scale:g}", dim, float(scale), float(offset))
        said = f"mapping says scale = {scale:g}" + (f", offset = {offset:g}" if offset else "")
    else:
        dim = expected if expected is not None else (declared.dimension if declared is not None else DIMENSIONLESS)
        unit = si_unit(dim)
        said = f"mapping gives no unit (SI: {unit.name!r})" if expected is not None or declared is not None else ""
    if expected is not None and mapping_unit is not None and not same_dimension(unit.dimension, expected):
        raise UnitError(f"{variable}: {said}, a {dimension_name(unit.dimension)}, but the host exchanges a "
                        f"{dimension_name(expected)} here")
    if declared is None:
        return unit
    normalising = scale is not None and expected is not None and expected == DIMENSIONLESS
    if not same_dimension(unit.dimension, declared.dimension):
        if normalising:
            return unit
        if expected is not None and not same_dimension(declared.dimension, expected):
            raise UnitError(f"{variable}: the FMU declares {declared.name!r}, a {dimension_name(declared.dimension)},"
                            f" but the host exchanges a {dimension_name(expected)} here: map a variable of that "
                            "quantity")
        raise UnitError(f"{variable}: {said} but the FMU declares {declared.name!r}, a "
                        f"{dimension_name(declared.dimension)}: {_fix(declared, False)}")
    magnitude = Unit(unit.name, unit.dimension, abs(unit.factor), unit.offset)
    if not same_scale(magnitude, declared):
        detail = f"factor {declared.factor:g}" + (f", offset {declared.offset:g}" if declared.offset else "")
        raise UnitError(f"{variable}: {said} but the FMU declares {declared.name!r} ({detail}): "
                        f"{_fix(declared, unit.factor < 0)}")
    return unit
