"""FMU functions beside model functions on ONE load-sensing pump, behind the interface of
:class:`hydraulics.circuit.HydraulicCircuit`.

The functions an :class:`~hydraulics.fmu.plan.FmuPlan` names are FMU instances (:class:`hydraulics.fmu.FmuActuator`,
cylinder or motor FMUs); the others stay model actuators and step in the hydraulic core's circuit (slopes included:
implicit friction, end stops and oil columns). An FMU function whose mapping has a ``supply_flow`` output joins the
pump: its flow of the last step is served first and the model functions share the rest (flow sharing), its last
outputs set its load-sensing demand (its ``pump_pressure`` output, else the pressure of the chamber its valve command
feeds + the margin), it gets the pump pressure as ``supply_pressure`` input where mapped, and its energy is its flow
at the pump pressure (one-step lag in flow and demand, none in energy). An FMU function without ``supply_flow``
supplies itself (``supply_pressure``: the system pressure; its energy: its ``pump_power`` output, else none:
:attr:`FmuPlan.energy_available`). FMU functions give no friction/end-stop slopes (0 in the output rows).

Host-sized cylinders (``sizing = "host"``) get their function's model parameters under the reference FMU's names
and its bore/rod as ``[geometry]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from .._core.binding import layout
from ..actuator import _TIME, ActuatorState, _ModelActuatorBase
from ..circuit import CircuitOutput, HydraulicCircuit, check_step_inputs, check_vector, circuit_output
from ..components import SupplyConfig
from .actuator import FmuActuator
from .plan import FmuPlan
from .reference import reference_cylinder_parameters

__all__ = ["MixedCircuit"]


class MixedCircuit:
    """n functions on one load-sensing pump, some FMUs (``plan``), the others model actuators (see the module
    docstring).

    Args:
        actuators: one model actuator per function, in the order of ``names``; those of the functions ``plan``
            names are replaced by their FMUs (their ``config`` sizes host-sized cylinders).
        names: the function names (the machine mapping's: slew, boom_lift, ...).
        supply: the pump (tank, relief and margin pressure, maximum flow, system pressure).
        plan: the validated FMU functions (:func:`hydraulics.fmu.plan.plan_fmu_functions`).

    Per step the results land in :attr:`buffer` in the hydraulic core's layout (per function its output row in
    :attr:`out`, then the pump totals in :attr:`totals`); :meth:`advance` steps from the inputs in :attr:`inputs`
    (3, n: valve commands, positions, velocities), as :class:`hydraulics.fmu.circuit.FmuCircuit`'s."""

    def __init__(self, actuators: Sequence[_ModelActuatorBase], names: Sequence[str], supply: SupplyConfig,
                 plan: FmuPlan) -> None:
        self.names, self.supply, self.plan = list(names), supply, plan
        if len(self.names) != len(actuators):
            raise ValueError("names must have one entry per actuator")
        n = len(self.names)
        self.actuators: list = list(actuators)
        #: function index → its FMU
        self.fmus: dict[int, FmuActuator] = {}
        self._build_fmus()
        model = [k for k in range(n) if k not in self.fmus]
        #: the model actuators whose core states the host steps (an FMU keeps its own)
        self.model_actuators = [self.actuators[k] for k in model]
        self._model_index = np.array(model, dtype=int)
        self._shared_index = [self.names.index(f) for f in plan.shared]
        #: the model functions, on the shared pump (None: every function is an FMU)
        self.model_circuit: HydraulicCircuit | None = None
        if model:
            self.model_circuit = HydraulicCircuit(self.model_actuators, supply, names=[self.names[k] for k in model])
        #: flow the shared-pump FMUs drew in the last step (m³/s, ≥ 0)
        self.fmu_flow_m3_s = 0.0
        lay = layout()
        n_out = len(lay.output)
        #: one step's results of all functions in the core's layout (rows, then the pump totals)
        self.buffer = np.zeros(n * n_out + len(lay.total))
        self.out = self.buffer[:n * n_out].reshape(n, n_out)
        self.totals = self.buffer[n * n_out:]
        self.inputs = np.zeros((3, n))
        self._col = {k: lay.out_index[k] for k in ("force", "pressure_a_pa", "pressure_b_pa")}
        self._tot = {k: lay.total_index[k] for k in ("pump_pressure_pa", "pump_flow_m3_s", "pump_power_w",
                                                     "pump_energy_j")}
        self.rotary = tuple(bool(a.rotary) for a in self.actuators)
        self._fmu_time_s = {k: 0.0 for k in self.fmus}  # each FMU's clock after its last step (s)
        self._saved_flow: float | None = None

    @property
    def n(self) -> int:
        """Number of functions."""
        return len(self.names)

    def _build_fmus(self) -> None:
        """One :class:`FmuActuator` per function of the plan; a host-sized cylinder gets its function's model
        parameters under the reference FMU's names and its bore/rod as ``[geometry]``."""
        plan, supply = self.plan, self.supply
        try:
            for name, mapping in plan.machine:
                k = self.names.index(name)
                c = self.actuators[k].config
                params = None
                if mapping.sizing == "host":
                    mapping = replace(mapping, geometry={"bore_m": c.bore_m, "rod_m": c.rod_m})
                    params = reference_cylinder_parameters(c, supply)
                fmu = FmuActuator(mapping, parameters=params, instance_name=f"{name}_fmu",
                                  model_description=plan.model_descriptions[name])
                fmu.supply_pressure_pa = supply.system_pressure_pa  # until the shared pump sets it
                fmu.tank_pressure_pa = supply.tank_pressure_pa
                self.actuators[k] = self.fmus[k] = fmu
        except BaseException:
            for fmu in self.fmus.values():
                fmu.close()
            raise

    # ------------------------------------------------------------------ the step
    def _fmu_demand_pa(self, k: int, u: float) -> float:
        """The load-sensing demand (Pa) of the shared-pump FMU of function ``k`` for valve command ``u``, from its
        last outputs: its ``pump_pressure`` (the pressure its own supply model delivers), else the pressure of the
        chamber ``u`` feeds (A for u > 0, B for u < 0) + the LS margin, else the standby pressure."""
        sp = self.supply
        o = self.fmus[k].outputs
        if "pump_pressure" in o:
            return o["pump_pressure"]
        fed = "pressure_a" if u > 0.0 else "pressure_b" if u < 0.0 else None
        if fed in o:
            return o[fed] + sp.margin_pressure_pa
        return sp.tank_pressure_pa + sp.margin_pressure_pa

    def step_arrays(self, u, pos, vel, dt: float) -> np.ndarray:
        """One step of ``dt`` (s) of the FMU functions and the model functions on the shared load-sensing pump;
        ``u``, ``pos``, ``vel``: (n,) valve commands, actuator positions and rates (unchecked). Fills and returns
        :attr:`buffer` (per function force, p_A, p_B — 0 where an FMU maps none — and the friction/end-stop/oil
        slopes, none from FMUs; then the pump totals).

        1. The model functions step in the core's circuit, their pump limited to Q_max minus the flow the
           shared-pump FMUs drew in the last step (served first: their valves are inside the FMUs).
        2. Pump pressure: the highest demand — the model functions' (the core's pump pressure) and the FMUs'
           (:meth:`_fmu_demand_pa`, from their last outputs) — within the relief setting.
        3. Each FMU steps; a shared-pump one with the pump pressure as its ``supply_pressure`` (where mapped), the
           others with the system pressure.
        4. Energy: the core's pump energy of the model functions + their compensators' throttling up to the pump
           pressure ((p_P − p_core)·Q_model) + every shared-pump FMU's supply flow (≥ 0) at the pump pressure,
           (p_P − p_T)·Q; self-supplied FMUs add their own ``pump_power`` (none: 0 here, and
           :attr:`FmuPlan.energy_available` is False).

        Raises :class:`hydraulics._core.binding.HydraulicStepError` (non-finite input or state of a model function)
        or FmuError (a failed FMU step)."""
        sp = self.supply
        rows, tot, c, t = self.out, self.totals, self._col, self._tot
        p_core, q_core, power = sp.tank_pressure_pa + sp.margin_pressure_pa, 0.0, 0.0
        mc = self.model_circuit
        if mc is not None:
            mi, core = self._model_index, mc.core
            core.struct.max_flow_m3_s = max(sp.max_flow_m3_s - self.fmu_flow_m3_s, 0.0)
            core.inputs[0], core.inputs[1], core.inputs[2] = u[mi], pos[mi], vel[mi]
            core.step(dt)  # HydraulicStepError on a non-finite input or state
            rows[mi] = core.out
            ct = core.totals
            p_core, q_core, power = ct[t["pump_pressure_pa"]], ct[t["pump_flow_m3_s"]], ct[t["pump_power_w"]]
        p_pump = p_core
        for k in self._shared_index:
            p_pump = max(p_pump, self._fmu_demand_pa(k, float(u[k])))
        p_pump = min(p_pump, sp.relief_pressure_pa)
        power += (p_pump - p_core) * q_core
        shared, flow = self._shared_index, 0.0
        cf, ca, cb = c["force"], c["pressure_a_pa"], c["pressure_b_pa"]
        for k, fmu in self.fmus.items():
            if k in shared:
                fmu.supply_pressure_pa = p_pump
            o = fmu.step(float(u[k]), float(pos[k]), float(vel[k]), dt)  # FmuError on a failed step
            self._fmu_time_s[k] = o.time_s
            row = rows[k]
            row[cf] = o.force
            row[ca] = o.pressure_a_pa if math.isfinite(o.pressure_a_pa) else 0.0
            row[cb] = o.pressure_b_pa if math.isfinite(o.pressure_b_pa) else 0.0
            if k in shared:
                q = max(o.supply_flow_m3_s, 0.0)
                flow += q
                power += (p_pump - sp.tank_pressure_pa) * q
            elif o.pump_power_w is not None:
                power += o.pump_power_w
        self.fmu_flow_m3_s = flow
        tot[t["pump_pressure_pa"]], tot[t["pump_flow_m3_s"]] = p_pump, q_core + flow
        tot[t["pump_power_w"]], tot[t["pump_energy_j"]] = power, power * dt
        return self.buffer

    def advance(self, dt: float) -> None:
        """One step of ``dt`` (s) with the commands, positions and velocities in :attr:`inputs` (3, n); the results
        land in :attr:`buffer` (:meth:`step_arrays`)."""
        i = self.inputs
        self.step_arrays(i[0], i[1], i[2], dt)

    # ------------------------------------------------------------------ HydraulicCircuit interface
    def step(self, u, position, velocity, dt: float) -> CircuitOutput:
        """Advance all functions by dt (s).  u, position, velocity: arrays of shape (n,) (actuator coordinates:
        stroke m | motor angle rad, and their rates)."""
        arr = check_step_inputs(self.n, u, position, velocity, dt)
        self.step_arrays(arr[0], arr[1], arr[2], dt)
        time_s = [self._fmu_time_s[k] if k in self.fmus else float(a.core_state[_TIME])
                  for k, a in enumerate(self.actuators)]
        return circuit_output(self.out.copy(), self.totals.copy(), self.rotary, dt, np.array(time_s))

    def reset(self, states: Sequence[ActuatorState | None] | None = None) -> None:
        """Reset every function (``None`` → its zero-load equilibrium); no FMU flow before the next step."""
        states = states if states is not None else [None] * self.n
        if len(states) != self.n:
            raise ValueError("states must have one entry per actuator")
        for a, st in zip(self.actuators, states):
            a.reset(st)
        self.fmu_flow_m3_s = 0.0

    def initialize_at_rest(self, loads, positions) -> None:
        """Closed valves holding ``loads`` (N | N·m) at ``positions`` (m | rad) per function: the model functions
        in their closed-valve equilibrium; the FMU functions at the system supply pressure, in the exact equilibrium
        where the mapping has ``[state]`` + ``[geometry]``, otherwise settled against the load
        (:meth:`FmuActuator.initialize_at_rest`); no FMU flow before the next step."""
        loads, positions = check_vector("loads", loads, self.n), check_vector("positions", positions, self.n)
        for k, (a, f, p) in enumerate(zip(self.actuators, loads, positions)):
            if k in self.fmus:
                a.supply_pressure_pa = self.supply.system_pressure_pa
                a.initialize_at_rest(float(f), float(p))
            else:
                a.reset(a.equilibrium_state(float(f), float(p)))
        self.fmu_flow_m3_s = 0.0

    def get_state(self) -> list[ActuatorState]:
        """Snapshot of all functions."""
        return [a.get_state() for a in self.actuators]

    def set_state(self, states: Sequence[ActuatorState]) -> None:
        """Restore a snapshot from :meth:`get_state`."""
        if len(states) != self.n:
            raise ValueError("states must have one entry per actuator")
        for a, st in zip(self.actuators, states):
            a.set_state(st)

    # ------------------------------------------------------------------ restart point
    @property
    def can_restart(self) -> bool:
        """Every FMU saves and restores its state (``canGetAndSetFMUstate``): :meth:`save` / :meth:`restore`."""
        return all(f.can_restart for f in self.fmus.values())

    def save(self) -> None:
        """Save every FMU's state and the flow the shared-pump FMUs drew, for :meth:`restore` (the model functions'
        core states are the caller's: :attr:`model_actuators`)."""
        for f in self.fmus.values():
            f.save()
        self._saved_flow = self.fmu_flow_m3_s

    def restore(self) -> None:
        """Back to the last :meth:`save` (the next step repeats that step)."""
        self.fmu_flow_m3_s = self._saved_flow
        for f in self.fmus.values():
            f.restore()

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Terminate and free every FMU instance."""
        for a in self.fmus.values():
            a.close()
        self.fmus.clear()
