"""The whole hydraulic circuit as a co-simulation FMU (FMI 2.0 / 3.0, through fmpy), behind the interface of
:class:`hydraulics.circuit.HydraulicCircuit`.

The reference circuit FMU (``python -m fidelity.crane_fmu build-circuit``; sources in
``hydraulics/fmus/hydraulic_circuit/``) is the hydraulic core's circuit step compiled into an FMU: n functions on one
load-sensing pump, with the flow sharing and compensator throttling of the model circuit. Its variables are named
after the core's layout (:mod:`hydraulics.fmus.circuit_variables`): per function ``<f>.<parameter field>``,
``<f>.initial_<state field>``, inputs ``<f>.valve_command`` / ``<f>.position`` / ``<f>.velocity``, outputs
``<f>.<output field>`` and ``<f>.state_<state field>``; ``circuit.<field>`` for the pump parameters and totals.

Security note: an FMU contains native code that runs inside this process with your rights; it is code you chose
to run. :class:`FmuCircuit` validates the archive, the model description, the platform binary and every variable
it uses (:func:`hydraulics.fmu.validate_fmu` + the layout check here) *before* the binary is loaded, so a wrong or
foreign FMU fails with a one-line :class:`~hydraulics.fmu.FmuError`, but the binary itself cannot be sandboxed:
only run FMUs you trust.

Per step the host makes three FMI calls: one set of all inputs, one doStep, one get of all outputs (pre-built
value-reference and value arrays, called through ctypes without per-call conversions). Reset and state restore
re-initialise the FMU (FMI reset, parameters and initial state in one set call, initialization), which restores
the state bit for bit.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import pathlib
import shutil
import tempfile
from collections.abc import Sequence

import numpy as np
from fmpy import extract
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from .._core.binding import layout
from ..actuator import DEFAULT_BACK_PRESSURE_PA, ActuatorState
from ..circuit import CircuitOutput, HydraulicCircuit, check_step_inputs, check_vector, circuit_output
from ..components import SupplyConfig
from ..fmus.circuit_variables import CIRCUIT_FIELDS, CIRCUIT_PREFIX, INPUTS
from .errors import FmuError
from .restart import FmuRestartPoint, Restartable, supports_restart
from .validate import validate_fmu

__all__ = ["FmuCircuit", "circuit_variable_names"]

_REAL = ("Real", "Float64")
_STATE_FIELDS = tuple(f.name for f in dataclasses.fields(ActuatorState))


def circuit_variable_names(names: Sequence[str]) -> dict[str, list[str]]:
    """The variable names a circuit FMU of functions ``names`` must have for this hydraulic core, by causality."""
    lay = layout()
    par, inp, out = [], [], []
    for f in names:
        par += [f"{f}.{x}" for x in lay.function] + [f"{f}.initial_{x}" for x in lay.state]
        inp += [f"{f}.{x}" for x in INPUTS]
        out += [f"{f}.{x}" for x in lay.output] + [f"{f}.state_{x}" for x in lay.state]
    par += [f"{CIRCUIT_PREFIX}.{x}" for x in CIRCUIT_FIELDS]
    out += [f"{CIRCUIT_PREFIX}.{x}" for x in lay.total]
    return {"parameter": par, "input": inp, "output": out}


def _fmu_functions(md) -> list[str]:
    """Function names of a circuit FMU: the prefixes of its ``<f>.valve_command`` inputs, in value-reference order."""
    suffix = f".{INPUTS[0]}"
    found = sorted((v.valueReference, v.name[:-len(suffix)]) for v in md.modelVariables
                   if v.causality == "input" and v.name.endswith(suffix))
    return [name for _, name in found]


class FmuCircuit(Restartable):
    """n hydraulic functions on one load-sensing pump, stepped by a circuit FMU (see the module docstring).

    Args:
        fmu_path: the circuit FMU (FMI 2.0 or 3.0 co-simulation, Linux x86_64 binary).
        names: the function names, in the order of the step's arrays (default: the FMU's, in value-reference order);
            they must be exactly the FMU's functions.
        parameters: (n, len(layout().function)) core parameter rows (``HydraulicCircuit.core.params``); None: the
            FMU's start values.
        supply: tank, relief and margin pressure and pump maximum flow; None: the FMU's start values.
        initial_states: one :class:`ActuatorState` per function at the first initialization; None: the zero-load
            equilibrium of :meth:`reset`.

    The interface is :class:`HydraulicCircuit`'s: :meth:`step` returns the same :class:`CircuitOutput`, and
    :meth:`reset`, :meth:`get_state`, :meth:`set_state`, :meth:`equilibrium_states` behave as there.
    """

    def __init__(self, fmu_path: str | os.PathLike, names: Sequence[str] | None = None,
                 parameters: np.ndarray | None = None, supply: SupplyConfig | None = None,
                 initial_states: Sequence[ActuatorState] | None = None,
                 instance_name: str = "hydraulic_circuit") -> None:
        self.fmu_path = pathlib.Path(fmu_path)
        lay = layout()
        if lay.state != _STATE_FIELDS:
            raise RuntimeError(f"hydraulic core state layout {lay.state} is not ActuatorState's {_STATE_FIELDS}")
        self.model_description = md = validate_fmu(self.fmu_path)
        found = _fmu_functions(md)
        if not found:
            raise FmuError(f"{self.fmu_path}: not a circuit FMU (no '<function>.{INPUTS[0]}' input)")
        self.names = list(names) if names is not None else found
        if sorted(self.names) != sorted(found):
            raise FmuError(f"{self.fmu_path}: the FMU's functions are {found}, not {self.names}")
        by_name = {v.name: v for v in md.modelVariables}
        expected = circuit_variable_names(self.names)
        for causality, var_names in expected.items():
            for name in var_names:
                var = by_name.get(name)
                if var is None:
                    raise FmuError(f"{self.fmu_path}: circuit FMU variable {name!r} is missing (the FMU does not "
                                   "match this hydraulic core's layout; rebuild it, for the crane: python -m "
                                   "fidelity.crane_fmu build-circuit)")
                if var.causality != causality or var.type not in _REAL:
                    raise FmuError(f"{self.fmu_path}: circuit FMU variable {name!r} has causality "
                                   f"{var.causality!r} and type {var.type}, expected {causality!r} Real/Float64")
        n, npar = len(self.names), len(lay.function)
        vr = {name: by_name[name].valueReference for names_ in expected.values() for name in names_}
        def start(name: str) -> float:
            if by_name[name].start is None:
                raise FmuError(f"{self.fmu_path}: parameter {name!r} has no start value: pass parameters and supply")
            return float(by_name[name].start)

        if parameters is None:
            parameters = np.array([[start(f"{f}.{x}") for x in lay.function] for f in self.names])
        self.parameters = np.array(parameters, dtype=float)
        if self.parameters.shape != (n, npar) or np.isnan(self.parameters).any():
            raise ValueError(f"parameters must be ({n}, {npar}) core rows without NaN, got shape "
                             f"{self.parameters.shape}")
        circuit = ({x: float(getattr(supply, x)) for x in CIRCUIT_FIELDS} if supply is not None
                   else {x: start(f"{CIRCUIT_PREFIX}.{x}") for x in CIRCUIT_FIELDS})
        self.circuit_parameters = circuit
        self.n = n
        self._i_time = lay.state.index("time_s")
        self.rotary = tuple(bool(r) for r in self.parameters[:, lay.function.index("rotary")])
        self._fields = {x: lay.function.index(x) for x in ("area_a", "area_b", "gear_ratio", "stop_lower",
                                                          "stop_upper")}
        # parameters + initial states: one set call at every (re-)initialization; state values filled per reset
        par_names = [f"{f}.{x}" for f in self.names for x in lay.function]
        par_names += [f"{CIRCUIT_PREFIX}.{x}" for x in CIRCUIT_FIELDS]
        st_names = [f"{f}.initial_{x}" for f in self.names for x in lay.state]
        self._init_vr = [vr[x] for x in par_names + st_names]
        self._init_values = np.concatenate([self.parameters.reshape(-1), [circuit[x] for x in CIRCUIT_FIELDS],
                                            np.zeros(len(st_names))])
        self._n_par = len(par_names)
        # per-step arrays, as CircuitCore's: inputs (u, position, velocity per function); outputs in the core's
        # layout (per function its output row, then the circuit totals), then the state after the step
        in_names = [f"{f}.{x}" for x in INPUTS for f in self.names]
        out_names = ([f"{f}.{x}" for f in self.names for x in lay.output] + [f"{CIRCUIT_PREFIX}.{x}" for x in lay.total]
                     + [f"{f}.state_{x}" for f in self.names for x in lay.state])
        self._fmi3 = md.fmiVersion.startswith("3")
        vr_type = ctypes.c_uint32 if self._fmi3 else ctypes.c_uint
        self._in_vr = (vr_type * len(in_names))(*(vr[x] for x in in_names))
        self._in_buf = (ctypes.c_double * len(in_names))()
        self.inputs = np.ctypeslib.as_array(self._in_buf).reshape(len(INPUTS), n)
        self._out_vr = (vr_type * len(out_names))(*(vr[x] for x in out_names))
        self._out_buf = (ctypes.c_double * len(out_names))()
        everything = np.ctypeslib.as_array(self._out_buf)
        n_core = n * len(lay.output) + len(lay.total)
        self.buffer = everything[:n_core]
        self.out = self.buffer[:n * len(lay.output)].reshape(n, len(lay.output))
        self.totals = self.buffer[n * len(lay.output):]
        self._state_out = everything[n_core:].reshape(n, len(lay.state))
        self._n_in, self._n_out = ctypes.c_size_t(len(in_names)), ctypes.c_size_t(len(out_names))
        self._t = 0.0
        self._initialized = False
        self._unzip = tempfile.mkdtemp(prefix="hyd_circuit_fmu_")
        self._fmu = None
        self._restart: FmuRestartPoint | None = None  # the corrector's restart point (Restartable)
        self.label = self.fmu_path.name
        try:
            extract(str(self.fmu_path), self._unzip)
            self._instantiate(instance_name)
        except Exception as exc:
            self.close()
            raise FmuError(f"{self.fmu_path.name}: cannot load/instantiate the FMU binary: {exc}") from exc
        self.reset(initial_states)

    # ------------------------------------------------------------------ FMI plumbing
    def _instantiate(self, instance_name: str) -> None:
        md = self.model_description
        mi = md.coSimulation.modelIdentifier
        if self._fmi3:
            self._fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
        else:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
        self._fmu.instantiate()
        self._restart = (FmuRestartPoint(self._fmu, self._fmi3, self.fmu_path.name) if supports_restart(md)
                         else None)
        dll, d, vp, sz = self._fmu.dll, ctypes.c_double, ctypes.c_void_p, ctypes.c_size_t
        self._component = vp(self._fmu.component)
        # own function pointers of the loaded binary (fmpy's wrappers convert the arguments at every call)
        if self._fmi3:
            b, pb = ctypes.c_bool, ctypes.POINTER(ctypes.c_bool)
            self._set_fn, self._get_fn, self._step_fn = (dll["fmi3SetFloat64"], dll["fmi3GetFloat64"],
                                                         dll["fmi3DoStep"])
            for fn in (self._set_fn, self._get_fn):
                fn.argtypes = [vp, ctypes.POINTER(ctypes.c_uint32), sz, ctypes.POINTER(d), sz]
            self._step_fn.argtypes = [vp, d, d, b, pb, pb, pb, ctypes.POINTER(d)]
            self._flags = [ctypes.c_bool() for _ in range(3)]
            self._last_time = d()
            self._step_refs = tuple(ctypes.byref(x) for x in (*self._flags, self._last_time))
        else:
            self._set_fn, self._get_fn, self._step_fn = dll["fmi2SetReal"], dll["fmi2GetReal"], dll["fmi2DoStep"]
            for fn in (self._set_fn, self._get_fn):
                fn.argtypes = [vp, ctypes.POINTER(ctypes.c_uint), sz, ctypes.POINTER(d)]
            self._step_fn.argtypes = [vp, d, d, ctypes.c_int]
        for fn in (self._set_fn, self._get_fn, self._step_fn):
            fn.restype = ctypes.c_int

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:
            raise FmuError(f"{self.fmu_path.name}: {what} failed at t={self._t:.6g} s: {exc}") from exc

    def _check(self, what: str, status: int) -> None:
        if status > 1:  # fmi2/fmi3 OK = 0, Warning = 1
            raise FmuError(f"{self.fmu_path.name}: {what} returned status {status} at t={self._t:.6g} s (the FMU's "
                           "log message is printed above)")

    def _set(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self._fmu.setFloat64(vrs, values) if self._fmi3 else self._fmu.setReal(vrs, values)

    def _initialize(self, states: Sequence[ActuatorState]) -> None:
        fmu = self._fmu
        if self._initialized:
            self._call("reset", fmu.reset)
        start = float(states[0].time_s)
        block = np.array([[getattr(s, x) for x in _STATE_FIELDS] for s in states], dtype=float)
        self._init_values[self._n_par:] = block.reshape(-1)
        if not self._fmi3:
            self._call("setupExperiment", fmu.setupExperiment, None, start)
        self._call("setting parameters and the initial state", self._set, self._init_vr, self._init_values.tolist())
        if self._fmi3:
            self._call("enterInitializationMode", fmu.enterInitializationMode, None, start)
        else:
            self._call("enterInitializationMode", fmu.enterInitializationMode)
        self._call("exitInitializationMode (parameter check)", fmu.exitInitializationMode)
        self._initialized = True
        self._t = start
        self._read()

    def _read(self) -> None:
        if self._fmi3:
            self._check("getFloat64", self._get_fn(self._component, self._out_vr, self._n_out, self._out_buf,
                                                   self._n_out))
        else:
            self._check("getReal", self._get_fn(self._component, self._out_vr, self._n_out, self._out_buf))
        if not np.isfinite(self.buffer).all():
            raise FmuError(f"{self.fmu_path.name}: non-finite output at t={self._t:.6g} s")

    def advance(self, dt: float) -> None:
        """One FMU step of ``dt`` (s) with the commands, positions and velocities in :attr:`inputs` (3, n); the
        results land in :attr:`out` (n, len(layout().output)) and :attr:`totals`, as :meth:`CircuitCore.step`'s
        (both arrays are reused). Three FMI calls: set all inputs, doStep, get all outputs."""
        comp = self._component
        if self._fmi3:
            self._check("setFloat64", self._set_fn(comp, self._in_vr, self._n_in, self._in_buf, self._n_in))
            self._check("doStep", self._step_fn(comp, self._t, dt, True, *self._step_refs))
            if self._flags[1].value or self._flags[2].value:
                raise FmuError(f"{self.fmu_path.name}: doStep ended early or requested termination at "
                               f"t={self._t:.6g} s")
        else:
            self._check("setReal", self._set_fn(comp, self._in_vr, self._n_in, self._in_buf))
            self._check("doStep", self._step_fn(comp, self._t, dt, 1))
        self._t += dt
        self._read()

    # ------------------------------------------------------------------ HydraulicCircuit interface
    def _vec(self, name: str, x) -> np.ndarray:
        return check_vector(name, x, self.n)

    def step(self, u, position, velocity, dt: float) -> CircuitOutput:
        """Advance all functions by dt (s).  u, position, velocity: arrays of shape (n,) (joint coordinates:
        stroke m | joint angle rad, and their rates)."""
        self.inputs[:] = check_step_inputs(self.n, u, position, velocity, dt)
        self.advance(dt)
        return circuit_output(self.out.copy(), self.totals.copy(), self.rotary, dt,
                              self._state_out[:, self._i_time].copy())

    def reset(self, states: Sequence[ActuatorState | None] | None = None) -> None:
        """Re-initialise every function (``None`` → the zero-load closed-valve equilibrium at the middle of its
        range, as the model actuators' ``reset()``)."""
        states = list(states) if states is not None else [None] * self.n
        if len(states) != self.n:
            raise ValueError("states must have one entry per function")
        full = []
        for k, st in enumerate(states):
            if st is None:
                lo, hi = self.parameters[k, self._fields["stop_lower"]], self.parameters[k, self._fields["stop_upper"]]
                mid = 0.5 * (lo + hi) if math.isfinite(lo) and math.isfinite(hi) else 0.0
                st = self._equilibrium(k, 0.0, mid, DEFAULT_BACK_PRESSURE_PA)
            elif not isinstance(st, ActuatorState):
                raise TypeError(f"state must be an ActuatorState, got {type(st).__name__}")
            full.append(st)
        self._initialize(full)

    def get_state(self) -> list[ActuatorState]:
        """Snapshot of all functions (the FMU's state outputs after the last step)."""
        return [ActuatorState(*row.tolist()) for row in self._state_out]

    def set_state(self, states: Sequence[ActuatorState]) -> None:
        """Restore a snapshot from :meth:`get_state` (exact: FMI reset + initialization from the state)."""
        if len(states) != self.n:
            raise ValueError("states must have one entry per function")
        self.reset(states)

    def _equilibrium(self, k: int, load: float, position: float, back_pressure_pa: float) -> ActuatorState:
        """Closed-valve state of function k holding ``load`` (N | N·m) at rest: the loaded chamber carries it, the
        other one sits at the back pressure (the formulas of the model actuators' ``equilibrium_state``)."""
        p, i = self.parameters[k], self._fields
        lo, hi = p[i["stop_lower"]], p[i["stop_upper"]]
        if not (math.isfinite(position) and lo <= position <= hi):
            raise ValueError(f"{self.names[k]}: position must be within [{lo}, {hi}], got {position!r}")
        if self.rotary[k]:
            dp = load / (p[i["gear_ratio"]] * p[i["area_a"]])
            pa, pb = (back_pressure_pa + dp, back_pressure_pa) if dp >= 0.0 else (back_pressure_pa,
                                                                                  back_pressure_pa - dp)
        else:
            aa, ab = p[i["area_a"]], p[i["area_b"]]
            pa, pb = (load + back_pressure_pa * ab) / aa, back_pressure_pa
            if pa < back_pressure_pa:
                pa, pb = back_pressure_pa, (back_pressure_pa * aa - load) / ab
        limit = self.circuit_parameters["relief_pressure_pa"]
        if max(pa, pb) > limit:
            raise ValueError(f"load {load!r} needs a chamber pressure of {max(pa, pb):.4g} Pa, above the relief "
                             f"setting {limit:.4g} Pa: the actuator cannot hold it")
        return ActuatorState(pa, pb)

    def equilibrium_states(self, loads, positions) -> list[ActuatorState]:
        """Closed-valve equilibrium states for per-function loads (N | N·m) and positions."""
        loads = self._vec("loads", loads)
        positions = self._vec("positions", positions)
        return [self._equilibrium(k, float(f), float(p), DEFAULT_BACK_PRESSURE_PA)
                for k, (f, p) in enumerate(zip(loads, positions))]

    @classmethod
    def from_circuit(cls, circuit: HydraulicCircuit, fmu_path: str | os.PathLike,
                     instance_name: str = "hydraulic_circuit") -> FmuCircuit:
        """The FMU with the parameters, supply, function names and current state of a model circuit."""
        return cls(fmu_path, names=circuit.names, parameters=circuit.core.params, supply=circuit.supply,
                   initial_states=circuit.get_state(), instance_name=instance_name)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Terminate and free the FMU instance and delete the extracted files."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        self._free_restart()
        if fmu is not None:
            for fn in (fmu.terminate, fmu.freeInstance):
                try:
                    fn()
                except Exception:
                    pass
        unzip = getattr(self, "_unzip", None)
        if unzip:
            shutil.rmtree(unzip, ignore_errors=True)
            self._unzip = None

    def __enter__(self) -> FmuCircuit:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
