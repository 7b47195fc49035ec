"""FMU-backed actuator: any FMI 2.0 / 3.0 co-simulation FMU behind the
:class:`~hydraulics.actuator.HydraulicActuator` interface, through fmpy.

Security note: an FMU contains native code that runs inside this process. Only run FMUs you trust. The archive,
the model description, the platform binary, every mapped variable and its unit are validated
(:mod:`hydraulics.fmu.validate`) *before* the binary is loaded, so a wrong or foreign FMU fails with
:class:`FmuError` instead of crashing the host.

The FMU's own log messages (the FMI logger callback) are collected per instance (:attr:`FmuActuator.log`); a
failing FMI call or a non-finite mapped output raises :class:`FmuError` carrying them and the simulation time.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import pathlib
import shutil
import tempfile
from collections import deque
from ctypes import byref, c_void_p
from dataclasses import dataclass

from fmpy import extract
from fmpy.fmi1 import printLogMessage
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave

from ..actuator import DEFAULT_BACK_PRESSURE_PA, ActuatorOutput, ActuatorState, HydraulicActuator, _check_inputs
from ..components import SupplyConfig
from ..units import UnitError, declared_unit
from .errors import FmuError
from .mapping import INPUT_KEYS, OUTPUT_KEYS, FmuMapping, VariableMap, load_mapping
from .restart import FmuRestartPoint, Restartable, supports_restart
from .validate import validate_fmu

try:  # fmpy's native proxy that formats the FMI 2.0 logger's printf arguments
    from fmpy.logging import addLoggerProxy
except (ImportError, OSError):  # no proxy for this platform: messages arrive unformatted
    addLoggerProxy = None

__all__ = ["FmuActuator", "FmuLog", "SettleResult", "fmi2_callbacks", "release_fmi2_callbacks"]

_logger = logging.getLogger(__name__)
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class FmuLog:
    """The log messages one FMU instance sent through the FMI logger callback (the last ``maxlen``)."""

    def __init__(self, maxlen: int = 200) -> None:
        self.messages: deque[str] = deque(maxlen=maxlen)
        self.total = 0  # messages received so far (including those dropped from ``messages``)

    def add(self, status: int, category: bytes | str | None, message: bytes | str | None) -> None:
        def text(x) -> str:
            return x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x or "")
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        cat = text(category)
        self.messages.append(f"[{label}{'/' + cat if cat and cat != label else ''}] {text(message).strip()}")
        self.total += 1

    def since(self, count: int) -> list[str]:
        """The messages received after the first ``count`` (as far as they are kept)."""
        new = self.total - count
        return list(self.messages)[-new:] if new > 0 else []

    def fmi3_callback(self, instance_environment, status, category, message) -> None:
        """The FMI 3.0 ``logMessage`` callback for fmpy's ``FMU3Slave.instantiate(logMessage=...)``."""
        self.add(status, category, message)


# FMI 2.0: fmpy's logger proxy keeps ONE Python logger for the process, so one dispatcher serves every instance
# and routes by the componentEnvironment pointer; messages of instances not registered here print as fmpy does.
_FMI2_LOGS: dict[int, FmuLog] = {}
_ENV_IDS = itertools.count(1)


def _fmi2_dispatch(env, instance_name, status, category, message) -> None:
    log = _FMI2_LOGS.get(env or 0)
    if log is None:
        printLogMessage(env, instance_name, status, category, message)
    else:
        log.add(status, category, message)


_FMI2_LOGGER = fmi2CallbackLoggerTYPE(_fmi2_dispatch)


def fmi2_callbacks(log: FmuLog) -> tuple[fmi2CallbackFunctions, int]:
    """FMI 2.0 callback functions that collect an instance's log messages in ``log`` (for
    ``FMU2Slave.instantiate(callbacks=...)``; keep them alive as long as the instance), and the key that
    :func:`release_fmi2_callbacks` takes after ``freeInstance``."""
    key = next(_ENV_IDS)
    cb = fmi2CallbackFunctions()
    cb.logger = _FMI2_LOGGER
    cb.allocateMemory = defaultCallbacks.allocateMemory
    cb.freeMemory = defaultCallbacks.freeMemory
    cb.componentEnvironment = c_void_p(key)
    if addLoggerProxy is not None:
        addLoggerProxy(byref(cb))
    _FMI2_LOGS[key] = log
    return cb, key


def release_fmi2_callbacks(key: int) -> None:
    """Stop routing the messages of the instance registered under ``key`` (after its ``freeInstance``)."""
    _FMI2_LOGS.pop(key, None)


@dataclass(frozen=True)
class SettleResult:
    """Outcome of :meth:`FmuActuator.settle` (force and load in N or N·m, pressures absolute in Pa)."""

    load: float
    force: float
    residual: float  # force − load at the end
    tolerance: float
    converged: bool  # |residual| ≤ tolerance with the valve closed
    settle_time_s: float  # FMU time the settling took
    time_s: float  # FMU clock after settling
    pressure_a_pa: float | None = None
    pressure_b_pa: float | None = None


class FmuActuator(Restartable, HydraulicActuator):
    """Actuator implemented by a co-simulation FMU (FMI 2.0 via FMU2Slave, FMI 3.0 via FMU3Slave).

    Args:
        mapping: path of a single-FMU mapping file, or an :class:`FmuMapping` (e.g. one function of
            :func:`~hydraulics.fmu.load_machine_mapping`).
        fmu_path: the FMU (default: the mapping's FMU path).
        parameters: extra parameter values in SI (name → value), applied after the mapping's ``[parameters]``;
            a name must be a mapped parameter (renamed and converted as the mapping says) or an FMU parameter
            (converted to the unit the FMU declares for it).
        initial_state: state at the first initialisation (needs a ``[state]`` table).
        model_description: the FMU's model description from a validation already done
            (:func:`~hydraulics.fmu.validate_machine_mapping`); None validates here.

    Attributes: ``supply_pressure_pa`` (Pa, absolute): the supply pressure the host gives, fed to a mapped
    ``supply_pressure`` input and used for the energy of a mapped ``supply_flow``; ``tank_pressure_pa``: the return
    pressure of that energy (pump power = (p_supply − p_tank)·Q_supply).
    """

    def __init__(self, mapping: str | os.PathLike | FmuMapping, fmu_path: str | os.PathLike | None = None,
                 parameters: dict[str, float] | None = None, initial_state: ActuatorState | None = None,
                 instance_name: str = "hydraulic_actuator", model_description=None) -> None:
        self.mapping = mapping if isinstance(mapping, FmuMapping) else load_mapping(mapping)
        path = fmu_path if fmu_path is not None else self.mapping.fmu_path
        if path is None:
            raise FmuError("no FMU path: give fmu_path or set [fmu] path in the mapping")
        self.fmu_path = pathlib.Path(path)
        self.rotary = self.mapping.kind == "motor"
        self.label = (f"{self.mapping.function} FMU {self.fmu_path.name!r}" if self.mapping.function
                      else f"FMU {self.fmu_path.name!r}")
        self.model_description = md = (model_description if model_description is not None
                                       else validate_fmu(self.fmu_path, self.mapping))
        by_name = {v.name: v for v in md.modelVariables}
        self._vr = {name: v.valueReference for name, v in by_name.items()}
        self._params = dict(self.mapping.parameters)
        for name, value in (parameters or {}).items():
            value = float(value)
            if not math.isfinite(value):
                raise FmuError(f"{self.label}: parameter {name!r} must be finite, got {value!r}")
            if name in self._params:
                self._params[name] = (self._params[name][0], value)
            else:
                var = by_name.get(name)
                if var is None or var.causality != "parameter":
                    raise FmuError(f"parameter {name!r} is not a parameter of {self.fmu_path.name}")
                try:  # an SI value, written in the unit the FMU declares for it
                    unit = declared_unit(md, var)
                except UnitError as exc:
                    raise FmuError(f"{self.label}: parameter {name!r}: {exc}") from None
                vm = VariableMap(name) if unit is None else VariableMap(name, unit.factor, unit.offset, unit.name)
                self._params[name] = (vm, value)
        self._fmi3 = md.fmiVersion.startswith("3")
        self.log = FmuLog()
        self._log_key: int | None = None
        self._unzip = tempfile.mkdtemp(prefix="hyd_fmu_")
        self._fmu = None
        self._restart: FmuRestartPoint | None = None  # the corrector's restart point (Restartable)
        self._restart_attributes = ("_t", "_last")
        self._t = 0.0
        try:
            extract(str(self.fmu_path), self._unzip)
            self._instantiate(instance_name)
        except FmuError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise self._error("cannot load/instantiate the FMU binary", str(exc), 0, with_time=False) from exc
        mi, mo = self.mapping.inputs, self.mapping.outputs
        self._in_keys = [k for k in INPUT_KEYS if k in mi]
        self._in_vr = [self._vr[mi[k].name] for k in self._in_keys]
        self._in_maps = [mi[k] for k in self._in_keys]
        self._out_keys = [k for k in OUTPUT_KEYS if k in mo]
        self._out_vr = [self._vr[mo[k].name] for k in self._out_keys]
        self._out_maps = [mo[k] for k in self._out_keys]
        self.supply_pressure_pa: float | None = None
        self.tank_pressure_pa: float = SupplyConfig().tank_pressure_pa
        self._last: dict[str, float] = {}
        self._initialized = False
        self.reset(initial_state)

    # -- FMI plumbing ---------------------------------------------------------
    def _instantiate(self, instance_name: str) -> None:
        md = self.model_description
        mi = md.coSimulation.modelIdentifier
        if self._fmi3:
            token = getattr(md, "instantiationToken", None) or md.guid
            self._fmu = FMU3Slave(guid=token, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
            self._fmu.instantiate(logMessage=self.log.fmi3_callback)
        else:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzip, modelIdentifier=mi,
                                  instanceName=instance_name)
            callbacks, self._log_key = fmi2_callbacks(self.log)
            self._fmu.instantiate(callbacks=callbacks)
        self._restart = FmuRestartPoint(self._fmu, self._fmi3, self.label) if supports_restart(md) else None

    def _error(self, what: str, detail: str = "", since: int = 0, with_time: bool = True) -> FmuError:
        """FmuError ``<label> <what> at t = … s: <the FMU's messages since ``since``> [<detail>]``."""
        messages = "; ".join(self.log.since(since)) or "the FMU logged no message"
        when = f" at t = {self._t:.6g} s" if with_time else ""
        tail = f" [{' '.join(detail.split())}]" if detail else ""
        return FmuError(f"{self.label} {what}{when}: {messages}{tail}")

    def _set(self, vrs: list[int], values: list[float]) -> None:
        if self._fmi3:
            self._fmu.setFloat64(vrs, values)
        else:
            self._fmu.setReal(vrs, values)

    def _get(self, vrs: list[int]) -> list[float]:
        return self._fmu.getFloat64(vrs) if self._fmi3 else self._fmu.getReal(vrs)

    def _call(self, what: str, fn, *args):
        count = self.log.total
        try:
            return fn(*args)
        except Exception as exc:
            raise self._error(f"{what} failed", str(exc), count) from exc

    def _initialize(self, state: ActuatorState | None) -> None:
        fmu = self._fmu
        if self._initialized:
            self._call("reset", fmu.reset)
        start = state.time_s if state is not None else 0.0
        self._t = start
        if not self._fmi3:
            self._call("setupExperiment", fmu.setupExperiment, None, start)
        vrs, vals = [], []
        for vm, value in self._params.values():
            vrs.append(self._vr[vm.name])
            vals.append(vm.to_fmu(value))
        if state is not None:
            if not self.can_set_state:
                raise FmuError(f"{self.label}: setting a state needs a [state] table (the FMU parameters or start "
                               "values of pressure_a and pressure_b); without one, use settle(load, position, "
                               "duration_s)")
            st_vals = {"pressure_a": state.pressure_a_pa, "pressure_b": state.pressure_b_pa,
                       "spool_position": state.spool_position, "spool_velocity": state.spool_velocity_1_s,
                       "predicted_position": state.predicted_position}
            for key, vm in self.mapping.state.items():
                vrs.append(self._vr[vm.name])
                vals.append(vm.to_fmu(st_vals[key]))
        if vrs:
            self._call("setting parameters", self._set, vrs, vals)
        if self._fmi3:
            self._call("enterInitializationMode", fmu.enterInitializationMode, None, start)
        else:
            self._call("enterInitializationMode", fmu.enterInitializationMode)
        self._call("exitInitializationMode (parameter check)", fmu.exitInitializationMode)
        self._initialized = True
        self._last = self._read_outputs(self.log.total)

    def _read_outputs(self, since: int = 0) -> dict[str, float]:
        raw = self._call("getReal", self._get, self._out_vr)
        out = {}
        for key, vm, val in zip(self._out_keys, self._out_maps, raw):
            si = vm.to_si(val)
            # a predicted position is NaN until the first step (no prediction yet); any other NaN/Inf is a failure
            if not math.isfinite(si) and not (key == "predicted_position" and math.isnan(si)):
                raise self._error(f"output {key!r} ({vm.name}) is {val!r}", since=since)
            out[key] = si
        return out

    @property
    def outputs(self) -> dict[str, float]:
        """The mapped outputs (SI, by mapping key) of the last step, or of the initialisation before the first."""
        return self._last

    # -- HydraulicActuator ----------------------------------------------------
    @property
    def can_set_state(self) -> bool:
        """The mapping's ``[state]`` sets the chamber pressures (exact reset(state)/set_state)."""
        return {"pressure_a", "pressure_b"} <= set(self.mapping.state)

    def step(self, u: float, position: float, velocity: float, dt: float) -> ActuatorOutput:
        _check_inputs(u, position, velocity, dt)
        si = {"valve_command": float(u), "position": float(position), "velocity": float(velocity),
              "supply_pressure": self.supply_pressure_pa}
        vals = []
        for key, vm in zip(self._in_keys, self._in_maps):
            if si[key] is None:
                raise FmuError(f"{self.label}: input 'supply_pressure' is mapped: set supply_pressure_pa (Pa) first")
            vals.append(vm.to_fmu(si[key]))
        self._call("setReal", self._set, self._in_vr, vals)
        count = self.log.total
        if self._fmi3:
            res = self._call("doStep", self._fmu.doStep, self._t, dt)
            if res[1]:
                raise self._error("doStep requested termination", since=count)
            if res[2]:  # instantiated with earlyReturnAllowed=False, so a partial step is an FMU error
                raise self._error(f"doStep returned early at t = {res[3]:.6g} s (requested t = {self._t + dt:.6g} s)",
                                  since=count)
        else:
            self._call("doStep", self._fmu.doStep, self._t, dt)
        self._t += dt
        o = self._last = self._read_outputs(count)
        g = o.get
        power = self._pump_power(o)
        return ActuatorOutput(
            force=o["force"], pressure_a_pa=g("pressure_a", math.nan), pressure_b_pa=g("pressure_b", math.nan),
            flow_a_m3_s=g("flow_a", math.nan), flow_b_m3_s=g("flow_b", math.nan),
            pump_pressure_pa=g("pump_pressure", math.nan), pump_flow_m3_s=g("pump_flow", math.nan),
            pump_power_w=power, friction=math.nan, end_stop=math.nan,
            spool_position=g("spool_position", math.nan), valve_opening=math.nan, flow_scale=math.nan,
            pump_energy_j=None if power is None else power * dt, throttling_loss_j=math.nan,
            leakage_loss_j=math.nan, hydraulic_work_j=math.nan, compression_energy_j=math.nan, time_s=self._t,
            required_supply_pa=math.nan, rotary=self.rotary, supply_flow_m3_s=g("supply_flow"),
        )

    def _pump_power(self, o: dict[str, float]) -> float | None:
        """Mapped pump_power; else supply_flow × (supply pressure − tank pressure) with the FMU's mapped
        supply_pressure output or the host's ``supply_pressure_pa``; else None (no energy from this FMU)."""
        if "pump_power" in o:
            return o["pump_power"]
        q = o.get("supply_flow")
        p = o.get("supply_pressure", self.supply_pressure_pa)
        if q is None or p is None:
            return None
        return (p - self.tank_pressure_pa) * q

    def reset(self, state: ActuatorState | None = None) -> None:
        """FMI reset + re-initialisation with the mapping parameters (and ``state`` if given: needs ``[state]``)."""
        if state is not None and not isinstance(state, ActuatorState):
            raise TypeError(f"state must be an ActuatorState, got {type(state).__name__}")
        self._initialize(state)

    def get_state(self) -> ActuatorState:
        o = self._last
        if "pressure_a" not in o or "pressure_b" not in o:
            raise FmuError(f"{self.label}: get_state needs outputs pressure_a and pressure_b in the mapping")
        return ActuatorState(o["pressure_a"], o["pressure_b"], o.get("spool_position", 0.0),
                             o.get("spool_velocity", 0.0), self._t, o.get("predicted_position", math.nan))

    def set_state(self, state: ActuatorState) -> None:
        """Restore by reset + initialisation from ``state`` (exact when the FMU's ``[state]`` entries cover all
        its states, as for the reference FMU)."""
        self.reset(state)

    def equilibrium_state(self, load: float, position: float,
                          back_pressure_pa: float = DEFAULT_BACK_PRESSURE_PA) -> ActuatorState:
        """Same closed-valve equilibrium as the model actuators, from ``[geometry]``."""
        g = self.mapping.geometry
        if not math.isfinite(load):
            raise ValueError(f"load must be finite, got {load!r}")
        if self.rotary:
            if not {"displacement_m3_rad", "gear_ratio"} <= set(g):
                raise FmuError(f"{self.label}: equilibrium_state needs [geometry] displacement_m3_rad and gear_ratio")
            dp = load / (g["gear_ratio"] * g["displacement_m3_rad"])
            return ActuatorState(back_pressure_pa + max(dp, 0.0), back_pressure_pa + max(-dp, 0.0))
        if {"area_a_m2", "area_b_m2"} <= set(g):
            aa, ab = g["area_a_m2"], g["area_b_m2"]
        elif {"bore_m", "rod_m"} <= set(g):
            aa = math.pi / 4 * g["bore_m"] ** 2
            ab = math.pi / 4 * (g["bore_m"] ** 2 - g["rod_m"] ** 2)
        else:
            raise FmuError(f"{self.label}: equilibrium_state needs [geometry] area_a_m2/area_b_m2 or bore_m/rod_m")
        pa, pb = (load + back_pressure_pa * ab) / aa, back_pressure_pa
        if pa < back_pressure_pa:
            pa, pb = back_pressure_pa, (back_pressure_pa * aa - load) / ab
        return ActuatorState(pa, pb)

    def _has_geometry(self) -> bool:
        g = set(self.mapping.geometry)
        if self.rotary:
            return {"displacement_m3_rad", "gear_ratio"} <= g
        return {"area_a_m2", "area_b_m2"} <= g or {"bore_m", "rod_m"} <= g

    # -- initialisation at rest ----------------------------------------------
    def settle(self, load: float, position: float, duration_s: float = 2.0, dt_s: float = 1e-3,
               tolerance: float | None = None) -> SettleResult:
        """Bring the FMU, from the state it is in, to rest against the static ``load`` (N or N·m) at ``position``.

        The host holds the rod (shaft) at ``position`` with velocity 0 and works the valve on the force error
        ``load − F``: a relay whose amplitude halves at each change of sign and doubles while the error stops
        shrinking, so neither the valve's gain nor its deadband need to be known. Once the error is within
        ``tolerance`` (default max(0.2 % of |load|, 20 N or N·m)) the valve is closed; the phase ends when the force
        has stayed within it with the valve closed for max(20 % of ``duration_s``, 50 ms). At most ``duration_s``
        of FMU time (steps of ``dt_s``) is spent; the FMU clock advances by what was used. For FMUs without a
        ``[state]`` table, whose only initial state is their own."""
        for name, val in (("load", load), ("position", position)):
            if not math.isfinite(val):
                raise ValueError(f"{name} must be finite, got {val!r}")
        if not (math.isfinite(duration_s) and duration_s > 0 and math.isfinite(dt_s) and 0 < dt_s <= duration_s):
            raise ValueError(f"need 0 < dt_s <= duration_s, got dt_s={dt_s!r}, duration_s={duration_s!r}")
        tol = max(2e-3 * abs(load), 20.0) if tolerance is None else float(tolerance)
        n_total = max(1, int(round(duration_s / dt_s)))
        n_hold = max(1, int(round(max(0.2 * duration_s, 0.05) / dt_s)))
        n_stall = max(1, int(round(0.05 / dt_s)))
        t0 = self._t
        force = self._last["force"]
        amp, last_sign, best, stall, held = 0.1, 0.0, math.inf, 0, 0
        for k in range(n_total):
            err = load - force
            if abs(err) <= tol:
                u = 0.0
                held += 1
                if held >= n_hold:
                    break
            else:
                held = 0
                sign = 1.0 if err > 0 else -1.0
                if last_sign and sign != last_sign:
                    amp, stall, best = max(0.5 * amp, 1e-3), 0, abs(err)
                elif abs(err) < 0.9 * best:
                    best, stall = abs(err), 0
                else:
                    stall += 1
                    if stall >= n_stall:
                        amp, stall, best = min(2.0 * amp, 1.0), 0, abs(err)
                last_sign = sign
                u = sign * amp
            force = self.step(u, position, 0.0, dt_s).force
        o = self._last
        result = SettleResult(load=float(load), force=force, residual=force - load, tolerance=tol,
                              converged=held >= n_hold or (abs(force - load) <= tol and held > 0),
                              settle_time_s=self._t - t0, time_s=self._t, pressure_a_pa=o.get("pressure_a"),
                              pressure_b_pa=o.get("pressure_b"))
        _logger.info("%s settled against %.6g in %.3g s: residual %.4g (tolerance %.3g, %s)", self.label, load,
                     result.settle_time_s, result.residual, tol, "converged" if result.converged else "NOT converged")
        return result

    def initialize_at_rest(self, load: float, position: float, settle_duration_s: float = 2.0
                           ) -> SettleResult | None:
        """Valve closed, at rest against ``load`` at ``position``: the closed-valve equilibrium through ``[state]``
        (with ``[geometry]``: exact, returns None), otherwise FMI reset + :meth:`settle` (returns its result)."""
        if self.can_set_state and self._has_geometry():
            self.reset(self.equilibrium_state(load, position))
            return None
        self.reset()
        return self.settle(load, position, settle_duration_s)

    # -- life cycle -----------------------------------------------------------
    def close(self) -> None:
        """Terminate and free the FMU instance and delete the extracted files."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        self._free_restart()
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
        key = getattr(self, "_log_key", None)
        if key is not None:
            release_fmi2_callbacks(key)
            self._log_key = None
        unzip = getattr(self, "_unzip", None)
        if unzip:
            shutil.rmtree(unzip, ignore_errors=True)
            self._unzip = None

    def __enter__(self) -> FmuActuator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
