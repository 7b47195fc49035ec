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

Pump pressure: ``p_P = max_i(p_fed,i + Δp_in,i)`` (≤ relief); the
difference ``p_P − (p_fed,i + Δp_in,i)`` is throttled in the compensator of
function i and booked as a throttling loss.  Pump power
``P = (p_P − p_T)·Σ Q_in,i``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .actuator import ActuatorOutput, ActuatorState, _ModelActuatorBase
from .components import SupplyConfig

__all__ = ["CircuitOutput", "HydraulicCircuit"]


@dataclass(frozen=True)
class CircuitOutput:
    """Per-function arrays (shape (n,)) plus pump totals for one step."""

    force: np.ndarray
    pressure_a_pa: np.ndarray
    pressure_b_pa: np.ndarray
    flow_a_m3_s: np.ndarray
    flow_b_m3_s: np.ndarray
    meter_in_flow_m3_s: np.ndarray
    flow_demand_m3_s: np.ndarray
    flow_scale: np.ndarray
    throttling_loss_j: np.ndarray
    pump_pressure_pa: float
    pump_flow_m3_s: float
    pump_power_w: float
    pump_energy_j: float
    outputs: tuple[ActuatorOutput, ...]


class HydraulicCircuit:
    """A set of native actuators fed by one load-sensing pump (:class:`SupplyConfig`)."""

    def __init__(self, actuators: Sequence[_ModelActuatorBase], supply: SupplyConfig | None = None,
                 names: Sequence[str] | None = None) -> None:
        if len(actuators) == 0:
            raise ValueError("a HydraulicCircuit needs at least one actuator")
        for i, a in enumerate(actuators):
            if not isinstance(a, _ModelActuatorBase):
                raise TypeError(f"actuator {i} must be a native actuator (ModelCylinderActuator/ModelMotorActuator),"
                                f" got {type(a).__name__}")
        self.actuators = list(actuators)
        self.supply = supply or actuators[0].supply
        for i, a in enumerate(self.actuators):
            if a.supply != self.supply:
                raise ValueError(f"actuator {i} was built with a different SupplyConfig than the circuit")
        self.names = list(names) if names is not None else [f"f{i}" for i in range(len(actuators))]
        if len(self.names) != len(self.actuators):
            raise ValueError("names must have one entry per actuator")

    @property
    def n(self) -> int:
        """Number of functions."""
        return len(self.actuators)

    def _vec(self, name: str, x) -> np.ndarray:
        arr = np.asarray(x, dtype=float).reshape(-1)
        if arr.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},), got {np.shape(x)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN/Inf: {arr}")
        return arr

    def step(self, u, position, velocity, dt: float) -> CircuitOutput:
        """Advance all functions by dt (s).  u, position, velocity: arrays of shape (n,)."""
        u = self._vec("u", u)
        position = self._vec("position", position)
        velocity = self._vec("velocity", velocity)
        if np.any(np.abs(u) > 1.0 + 1e-9):
            raise ValueError(f"valve commands must be in [-1, 1], got {u}")
        if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
            raise ValueError(f"time step dt must be in (0, 1] s, got {dt!r}")
        demand = np.array([a.flow_demand_m3_s(float(ui), dt) for a, ui in zip(self.actuators, u)])
        total = float(demand.sum())
        s = 1.0 if total <= self.supply.max_flow_m3_s else self.supply.max_flow_m3_s / total
        outs = tuple(a.step(float(ui), float(p), float(v), dt, flow_scale=s)
                     for a, ui, p, v in zip(self.actuators, u, position, velocity))
        q_in = np.array([o.pump_flow_m3_s for o in outs])
        active = q_in > 0.0
        p_req = np.array([o.required_supply_pa for o in outs])
        standby = self.supply.tank_pressure_pa + self.supply.margin_pressure_pa
        p_pump = float(min(max(p_req.max(initial=standby), standby), self.supply.relief_pressure_pa))
        pt = self.supply.tank_pressure_pa
        # each function's own bookkeeping charges (p_req,i − p_T)·Q_in,i; the rest is compensator throttling
        extra = np.where(active, np.maximum(p_pump - p_req, 0.0) * q_in * dt, 0.0)
        thr = np.array([o.throttling_loss_j for o in outs]) + extra
        e_pump = float(sum(o.pump_energy_j for o in outs) + extra.sum())
        q_total = float(q_in.sum())
        return CircuitOutput(
            force=np.array([o.force for o in outs]),
            pressure_a_pa=np.array([o.pressure_a_pa for o in outs]),
            pressure_b_pa=np.array([o.pressure_b_pa for o in outs]),
            flow_a_m3_s=np.array([o.flow_a_m3_s for o in outs]),
            flow_b_m3_s=np.array([o.flow_b_m3_s for o in outs]),
            meter_in_flow_m3_s=q_in, flow_demand_m3_s=demand, flow_scale=np.full(self.n, s),
            throttling_loss_j=thr, pump_pressure_pa=p_pump, pump_flow_m3_s=q_total,
            pump_power_w=e_pump / dt, pump_energy_j=e_pump, outputs=outs,
        )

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
