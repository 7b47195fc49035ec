"""ctypes binding of the hydraulic core (``core.c``): loading the library, its layouts, and a circuit of functions.

One job: give Python the core's circuit step on numpy storage. The library is compiled at first use into the
per-user cache (:mod:`hydraulics._core.builder`); without a C compiler it loads a prebuilt library exported
for exactly these sources (``$FORWARDER_COMPILED_PREBUILT``), otherwise :func:`load` raises
:class:`CoreUnavailableError` naming the fix. Field names and orders of the parameter, output, total and
state tables are read from the library (``hc_layout``), never repeated here.

Export for a machine without a compiler: ``python -m hydraulics._core.binding --export DIR``.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .builder import CLibrary, CompiledBuildError, find_compiler

__all__ = ["CORE_DIR", "CORE_SOURCE", "CORE_HEADER", "LIBRARY", "CoreUnavailableError", "HydraulicStepError",
           "HcCircuit", "Layout", "load", "layout", "function_row", "new_state", "CircuitCore"]

CORE_DIR = pathlib.Path(__file__).resolve().parent
CORE_SOURCE = CORE_DIR / "core.c"
CORE_HEADER = CORE_DIR / "core.h"
LIBRARY = CLibrary("hydraulics_core", sources=(CORE_SOURCE,), headers=(CORE_HEADER,), include_dirs=(CORE_DIR,))

_RC = {-1: "the circuit has no functions or more than the core handles (HC_MAX_FUNCTIONS)",
       -2: "non-finite valve command, position or velocity, or a time step that is not finite and > 0",
       -3: "the step produced a non-finite chamber state (state left unchanged)"}


class CoreUnavailableError(RuntimeError):
    """The core library cannot be built or loaded (no C compiler and no prebuilt library)."""


class HydraulicStepError(ValueError):
    """The core rejected a step (see the message)."""


class HcCircuit(ctypes.Structure):
    """Mirror of ``HcCircuit`` in core.h (checked against ``hc_sizeof_circuit`` at load)."""

    _fields_ = [("n", ctypes.c_int), ("tank_pressure_pa", ctypes.c_double),
                ("relief_pressure_pa", ctypes.c_double), ("margin_pressure_pa", ctypes.c_double),
                ("max_flow_m3_s", ctypes.c_double), ("functions", ctypes.POINTER(ctypes.c_double))]


@dataclass(frozen=True)
class Layout:
    """Column names of the core's tables (core.h X-macros), in memory order."""

    function: tuple[str, ...]
    output: tuple[str, ...]
    total: tuple[str, ...]
    state: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_index", {n: i for i, n in enumerate(self.output)})
        object.__setattr__(self, "total_index", {n: i for i, n in enumerate(self.total)})


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    d, vp, dp = ctypes.c_double, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)
    lib.hc_circuit_step.argtypes = [vp, vp, vp, vp, vp, d, vp]
    lib.hc_circuit_step.restype = ctypes.c_int
    for name, n in (("hc_orifice_flow", 4), ("hc_orifice_flow_derivative", 4), ("hc_smooth_min", 3),
                    ("hc_valve_opening", 2)):
        getattr(lib, name).argtypes = [d] * n
        getattr(lib, name).restype = d
    lib.hc_spool_step.argtypes = [dp, dp, d, d, d, d]
    lib.hc_spool_step.restype = None
    lib.hc_cavitation_factor.argtypes = [d, d, d, d, dp]
    lib.hc_cavitation_factor.restype = d
    lib.hc_cavitation_excess.argtypes = [d] * 5
    lib.hc_cavitation_excess.restype = d
    lib.hc_bulk_modulus.argtypes = [d] * 7 + [dp]
    lib.hc_bulk_modulus.restype = d
    lib.hc_stribeck_friction.argtypes = [d] * 6
    lib.hc_stribeck_friction.restype = d
    lib.hc_end_stop_force.argtypes = [d] * 7
    lib.hc_end_stop_force.restype = d
    lib.hc_stribeck_friction_slope.argtypes = [d] * 6
    lib.hc_stribeck_friction_slope.restype = d
    lib.hc_end_stop_slopes.argtypes = [d] * 7 + [dp, dp]
    lib.hc_end_stop_slopes.restype = None
    lib.hc_layout.argtypes = []
    lib.hc_layout.restype = ctypes.c_char_p
    lib.hc_sizeof_circuit.argtypes = []
    lib.hc_sizeof_circuit.restype = ctypes.c_int
    return lib


def _parse_layout(text: str) -> Layout:
    parts = dict(p.split(":", 1) for p in text.split(";"))
    return Layout(*(tuple(parts[k].split()) for k in ("function", "output", "total", "state")))


_LIB: ctypes.CDLL | None = None
_LAYOUT: Layout | None = None


def load() -> ctypes.CDLL:
    """The loaded core library (built at first use), or :class:`CoreUnavailableError`."""
    global _LIB, _LAYOUT
    if _LIB is None:
        try:
            path = LIBRARY.build(find_compiler())
        except CompiledBuildError as exc:
            if find_compiler() is None:
                raise CoreUnavailableError(
                    "the hydraulic model runs on its C core (hydraulics/_core/core.c) and no C compiler was found to "
                    "build it: install gcc (apt-get install gcc), or set $FORWARDER_COMPILED_PREBUILT to a folder "
                    "exported with `python -m hydraulics._core.binding --export DIR`") from None
            raise CoreUnavailableError(str(exc)) from None
        try:
            lib = _declare(ctypes.CDLL(str(path)))
        except OSError as exc:
            raise CoreUnavailableError(f"cannot load the hydraulic core {path}: {exc}") from None
        if lib.hc_sizeof_circuit() != ctypes.sizeof(HcCircuit):
            raise CoreUnavailableError(f"{path}: HcCircuit has {lib.hc_sizeof_circuit()} bytes, the binding "
                                       f"{ctypes.sizeof(HcCircuit)}: core.h and binding.py disagree")
        _LAYOUT = _parse_layout(lib.hc_layout().decode())
        _LIB = lib
    return _LIB


def layout() -> Layout:
    """The core's table layouts (loads the library)."""
    load()
    assert _LAYOUT is not None
    return _LAYOUT


def function_row(**values: float) -> np.ndarray:
    """One parameter row (float64, ``Layout.function`` order) from every field of ``core.h`` by name."""
    names = layout().function
    unknown = set(values) - set(names)
    missing = [n for n in names if n not in values]
    if unknown or missing:
        raise ValueError(f"core parameter row: unknown fields {sorted(unknown)}, missing fields {missing}")
    return np.array([float(values[n]) for n in names], dtype=float)


def new_state(pressure_a_pa: float, pressure_b_pa: float, spool_position: float = 0.0,
              spool_velocity_1_s: float = 0.0, time_s: float = 0.0,
              predicted_position: float = math.nan) -> np.ndarray:
    """A state block (float64, ``Layout.state`` order: p_A Pa, p_B Pa, x_v, x_v' 1/s, t s, the actuator position
    the last step predicted for its end — NaN: no displacement correction at the next step)."""
    return np.array([pressure_a_pa, pressure_b_pa, spool_position, spool_velocity_1_s, time_s, predicted_position],
                    dtype=float)


class CircuitCore:
    """n functions on one load-sensing pump, stepped by ``hc_circuit_step``.

    ``params``: (n, len(Layout.function)) rows (:func:`function_row`); ``states``: one float64 block of
    ``len(Layout.state)`` per function, owned by the caller and advanced in place (several circuits may share a
    block). After :meth:`step`, :attr:`out` (n, len(Layout.output)) and :attr:`totals` hold the results; both
    arrays are reused, so copy what must outlive the next step.
    """

    def __init__(self, params: np.ndarray, tank_pressure_pa: float, relief_pressure_pa: float,
                 margin_pressure_pa: float, max_flow_m3_s: float, states: Sequence[np.ndarray]) -> None:
        self.lib = load()
        lay = layout()
        self.params = np.ascontiguousarray(params, dtype=float)
        n = self.params.shape[0]
        if self.params.shape != (n, len(lay.function)) or n < 1 or len(states) != n:
            raise ValueError(f"CircuitCore needs (n, {len(lay.function)}) parameters and n state blocks, got "
                             f"{self.params.shape} and {len(states)}")
        for s in states:
            if not (isinstance(s, np.ndarray) and s.dtype == np.float64 and s.shape == (len(lay.state),)
                    and s.flags.c_contiguous):
                raise ValueError(f"state blocks must be C-contiguous float64 arrays of shape ({len(lay.state)},)")
        self.n = n
        self.states = list(states)
        self.state_pointers = (ctypes.c_void_p * n)(*(s.ctypes.data for s in self.states))
        self.struct = HcCircuit(n, tank_pressure_pa, relief_pressure_pa, margin_pressure_pa, max_flow_m3_s,
                                self.params.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        self.inputs = np.zeros((3, n))  # u, position, velocity
        self.buffer = np.zeros(n * len(lay.output) + len(lay.total))
        self.out = self.buffer[:n * len(lay.output)].reshape(n, len(lay.output))
        self.totals = self.buffer[n * len(lay.output):]
        self._args = (ctypes.byref(self.struct), ctypes.addressof(self.state_pointers), self.inputs[0].ctypes.data,
                      self.inputs[1].ctypes.data, self.inputs[2].ctypes.data)
        self._out_ptr = self.buffer.ctypes.data

    def step(self, dt: float) -> None:
        """Advance all functions by ``dt`` (s) with the commands, positions and velocities in :attr:`inputs`."""
        s, st, u, p, v = self._args
        rc = self.lib.hc_circuit_step(s, st, u, p, v, dt, self._out_ptr)
        if rc:
            raise HydraulicStepError(f"hydraulic core rejected the step (dt = {dt!r} s): {_RC.get(rc, rc)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build the hydraulic core library; --export copies it for a "
                                                 "compiler-less machine ($FORWARDER_COMPILED_PREBUILT).",
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--export", type=pathlib.Path, default=None, metavar="DIR",
                        help="copy the built library to DIR/<sources hash>/; none: only build it")
    args = parser.parse_args(argv)
    cc = find_compiler()
    print(LIBRARY.export(args.export, cc) if args.export else LIBRARY.build(cc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
