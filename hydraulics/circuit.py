"""Several actuators on ONE shared load-sensing pump.

Flow sharing (post-compensated / flow-sharing LS valves, e.g. Danfoss PVG
with PVB "flow sharing" or Rexroth LUDV; Scherer et al., "Load-sensing
hydraulics", and the LUDV principle): all compensators see the same spool
pressure drop ``p_P − p_LS,max``.  When the summed demand exceeds the pump's
maximum flow, the pump pressure sags, the common spool drop falls to
``s²·Δp_margin`` and every function receives the same fraction

    s = min(1, Q_max / Σ_i Q_demand,i)

of its demand (``Q_demand,i = C_in,i·|x_i|·sqrt(Δp_margin)``), i.e. all
functions slow down proportionally.  s is computed once per step from the
predicted spool positions (explicit coupling between functions, implicit
within each function).

Pump pressure: ``p_P = max_i(p_fed,i + Δp_in,i)`` within [standby, relief]; the
difference ``p_P − (p_fed,i + Δp_in,i)`` is throttled in the compensator of
function i and booked as a throttling loss.  Pump power
``P = (p_P − p_T)·Σ Q_in,i``.

One call of the hydraulic core (:mod:`hydraulics._core`) steps all functions; it advances the actuators' own
state blocks in place, so ``get_state``/``set_state`` of the circuit and of each actuator stay in step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ._core.binding import CircuitCore, layout
from .actuator import _TIME, ActuatorOutput, ActuatorState, _ModelActuatorBase, actuator_output
from .components import SupplyConfig

__all__ = ["CircuitOutput", "HydraulicCircuit"]


@dataclass(frozen=True)
class CircuitOutput:
    """Per-function arrays (shape (n,)) plus pump totals for one step; :attr:`outputs` gives the same step as one
    :class:`ActuatorOutput` per function (built on first access)."""

    force: np.ndarray
    pressure_a_pa: np.ndarray
    pressure_b_pa: np.ndarray
    flow_a_m3_s: np.ndarray
    flow_b_m3_s: np.ndarray
    meter_in_flow_m3_s: np.ndarray
    flow_demand_m3_s: np.ndarray
    flow_scale: np.ndarray
    throttling_loss_j: np.ndarray
    force_position_slope: np.ndarray  # d(end stop - friction)/d position (N/m | N m/rad), for an implicit coupling
    force_velocity_slope: np.ndarray  # d(end stop - friction)/d velocity (N s/m | N m s/rad)
    pump_pressure_pa: float
    pump_flow_m3_s: float
    pump_power_w: float
    pump_energy_j: float
    core_outputs: np.ndarray = field(repr=False)  # (n, len(layout().output)) the core's output rows
    core_totals: np.ndarray = field(repr=False)  # the core's circuit totals
    rotary: tuple[bool, ...] = field(repr=False, default=())
    dt_s: float = field(repr=False, default=math.nan)
    time_s: np.ndarray = field(repr=False, default=None)  # (n,) actuator clocks after the step

    @functools.cached_property
    def outputs(self) -> tuple[ActuatorOutput, ...]:
        """One :class:`ActuatorOutput` per function (pump pressure and flow scale: the circuit's)."""
        return tuple(actuator_output(self.core_outputs[k], self.core_totals, r, self.dt_s, float(self.time_s[k]))
                     for k, r in enumerate(self.rotary))


@functools.cache
def _columns() -> tuple[dict[str, int], dict[str, int]]:
    """Column of every output and total field in the core's tables (read once from the library's layout)."""
    lay = layout()
    return {k: i for i, k in enumerate(lay.output)}, {k: i for i, k in enumerate(lay.total)}


def check_vector(name: str, x, n: int) -> np.ndarray:
    """``x`` as a finite float array of shape (n,), else ValueError naming ``name``."""
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {np.shape(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN/Inf: {arr}")
    return arr


def check_step_inputs(n: int, u, position, velocity, dt: float) -> np.ndarray:
    """The (3, n) input table of one circuit step (valve commands in [−1, 1], positions, velocities), after checking
    shapes, finiteness and 0 < dt ≤ 1 s; ValueError with the precise reason otherwise."""
    try:
        arr = np.asarray((u, position, velocity), dtype=float)
    except (TypeError, ValueError):  # ragged inputs
        arr = np.zeros(0)
    if arr.shape != (3, n) or not np.isfinite(arr).all() or np.abs(arr[0]).max() > 1.0 + 1e-9:
        for name, x in (("u", u), ("position", position), ("velocity", velocity)):
            check_vector(name, x, n)  # raises the precise message
        raise ValueError(f"valve commands must be in [-1, 1], got {np.asarray(u)}")
    if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
        raise ValueError(f"time step dt must be in (0, 1] s, got {dt!r}")
    return arr


def circuit_output(out: np.ndarray, totals: np.ndarray, rotary: tuple[bool, ...], dt: float,
                   time_s: np.ndarray) -> CircuitOutput:
    """:class:`CircuitOutput` from the core's output rows ``out`` (n, layout().output) and ``totals`` of one step
    (both owned by the result)."""
    c, tt = _columns()
    t, n = totals.tolist(), out.shape[0]
    return CircuitOutput(
        force=out[:, c["force"]], pressure_a_pa=out[:, c["pressure_a_pa"]], pressure_b_pa=out[:, c["pressure_b_pa"]],
        flow_a_m3_s=out[:, c["flow_a_m3_s"]], flow_b_m3_s=out[:, c["flow_b_m3_s"]],
        meter_in_flow_m3_s=out[:, c["meter_in_flow_m3_s"]], flow_demand_m3_s=out[:, c["flow_demand_m3_s"]],
        flow_scale=np.full(n, t[tt["flow_scale"]]), throttling_loss_j=out[:, c["throttling_loss_j"]],
        force_position_slope=out[:, c["force_position_slope"]], force_velocity_slope=out[:, c["force_velocity_slope"]],
        pump_pressure_pa=t[tt["pump_pressure_pa"]], pump_flow_m3_s=t[tt["pump_flow_m3_s"]],
        pump_power_w=t[tt["pump_power_w"]], pump_energy_j=t[tt["pump_energy_j"]], core_outputs=out,
        core_totals=totals, rotary=rotary, dt_s=dt, time_s=time_s)


class HydraulicCircuit:
    """A set of model actuators fed by one load-sensing pump (:class:`SupplyConfig`).

    :attr:`core` is the circuit in the hydraulic core (parameter table, the actuators' state blocks, output
    buffers), which the compiled Exudyn hot path steps directly."""

    def __init__(self, actuators: Sequence[_ModelActuatorBase], supply: SupplyConfig | None = None,
                 names: Sequence[str] | None = None) -> None:
        if len(actuators) == 0:
            raise ValueError("a HydraulicCircuit needs at least one actuator")
        for i, a in enumerate(actuators):
            if not isinstance(a, _ModelActuatorBase):
                raise TypeError(f"actuator {i} must be a model actuator (ModelCylinderActuator/ModelMotorActuator),"
                                f" got {type(a).__name__}")
        self.actuators = list(actuators)
        self.supply = supply or actuators[0].supply
        for i, a in enumerate(self.actuators):
            if a.supply != self.supply:
                raise ValueError(f"actuator {i} was built with a different SupplyConfig than the circuit")
        self.names = list(names) if names is not None else [f"f{i}" for i in range(len(actuators))]
        if len(self.names) != len(self.actuators):
            raise ValueError("names must have one entry per actuator")
        sp = self.supply
        self.core = CircuitCore(np.stack([a.core_parameters for a in self.actuators]), sp.tank_pressure_pa,
                                sp.relief_pressure_pa, sp.margin_pressure_pa, sp.max_flow_m3_s,
                                [a.core_state for a in self.actuators])
        self._rotary = tuple(bool(a.rotary) for a in self.actuators)

    @property
    def n(self) -> int:
        """Number of functions."""
        return len(self.actuators)

    def _vec(self, name: str, x) -> np.ndarray:
        return check_vector(name, x, self.n)

    def step(self, u, position, velocity, dt: float) -> CircuitOutput:
        """Advance all functions by dt (s).  u, position, velocity: arrays of shape (n,)."""
        core = self.core
        core.inputs[:] = check_step_inputs(self.n, u, position, velocity, dt)
        core.step(dt)
        return circuit_output(core.out.copy(), core.totals.copy(), self._rotary, dt,
                              np.array([st[_TIME] for st in core.states]))

    def reset(self, states: Sequence[ActuatorState | None] | None = None) -> None:
        """Reset every actuator (``None`` → zero-load equilibrium)."""
        states = states if states is not None else [None] * self.n
        if len(states) != self.n:
            raise ValueError("states must have one entry per actuator")
        for a, st in zip(self.actuators, states):
            a.reset(st)

    def get_state(self) -> list[ActuatorState]:
        """Snapshot of all actuators."""
        return [a.get_state() for a in self.actuators]

    def set_state(self, states: Sequence[ActuatorState]) -> None:
        """Restore a snapshot from :meth:`get_state`."""
        if len(states) != self.n:
            raise ValueError("states must have one entry per actuator")
        for a, st in zip(self.actuators, states):
            a.set_state(st)

    def equilibrium_states(self, loads, positions) -> list[ActuatorState]:
        """Closed-valve equilibrium states for per-function loads (N | N·m) and positions."""
        loads = self._vec("loads", loads)
        positions = self._vec("positions", positions)
        return [a.equilibrium_state(float(f), float(p)) for a, f, p in zip(self.actuators, loads, positions)]
