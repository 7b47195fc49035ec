"""Cross-check of the hydraulic core against Exudyn's own hydraulic actuator on the boom-lift cylinder.

    python benchmarks/hydraulic_crosscheck.py [--json PATH] [--png PATH] [--h-ms 1.0] [--fine-h-ms 0.25]

One rigid main boom (the forwarder's ``j2`` revolute joint, boom mass and box inertia from ``fidelity.spec``,
a payload point mass at the boom tip standing in for jib, telescope and grapple) is lifted by the lift cylinder
(``spec.lift_cylinder`` mounts, the sized lift cylinder of ``fidelity.crane_drives``) in two Exudyn systems:

(a) **core**: the cylinder force of :class:`hydraulics.ModelCylinderActuator` (the C hydraulic core), computed
    once per solver step in a pre-step user function from the stroke and stroke rate at the start of the step
    (explicit coupling) and applied as the constant force of a zero-stiffness ``SpringDamper`` between the
    two bushings;
(b) **exudyn**: ``ObjectConnectorHydraulicActuatorSimple`` between the same bushings, its two chamber
    pressures ODE1 coordinates integrated implicitly with the multibody system.

The parameters are matched and what (b) lacks is switched off in (a) through the public configs
(:func:`matched_cylinder_config`, :func:`matched_supply_config`): no spool dynamics (bandwidth 1e5 Hz, no
deadband), constant bulk modulus law (no air release: ``min_modulus_fraction = 1``), no friction, no leakage,
symmetric orifices (``meter_out_factor = 1``), pump with ample flow and a margin so large that the meter-in
drop is ``p_S − p_fed`` (the relief setting acts as the constant supply pressure ``p_S`` of (b)), a 1 kPa
laminar transition.  End stops cannot be switched off; the stroke stays inside the range, so their force is
zero (recorded).  Exudyn's valve law ``Q = Av·Q_n·sign(Δp)·sqrt(|Δp|)`` takes ``Q_n = C_v =
rated_flow/sqrt(rated_Δp)``, ``valveOpening0 = u`` and ``valveOpening1 = −u``.

Both start from pressures that hold the boom still: (a) :meth:`ModelCylinderActuator.equilibrium_state` at the
static cylinder load (virtual work on the joint), (b) Exudyn's static initialization (distance constraint,
static solve with frozen pressures, piston-side pressure raised by the constraint force over the piston area).

Scenario: hold 0.2 s, u = +0.5 for 0.8 s (lift), 0 for 0.5 s (the pressures ring and settle), u = −0.5 for
0.5 s, 0 to the end (2 s).  Stroke, p_A and p_B are sampled every 1 ms and compared (max and RMS difference
relative to the signal's range over the run), with the ringing frequency after the valve closes at 1.0 s.
Writes JSON (``--json``, default ``out/hydraulic_crosscheck.json``) and a plot (``--png``, default
``out/hydraulic_crosscheck.png``).
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import platform
import sys
import time
from dataclasses import dataclass, replace

import exudyn as exu
import exudyn.utilities as eu
import numpy as np

from fidelity.crane_drives import crane_sizing
from fidelity.kinematics import cylinder_length_m
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, ForwarderSpec
from hydraulics import CylinderConfig, ModelCylinderActuator, SupplyConfig
from hydraulics.components import EndStopConfig, FrictionConfig
from infra import cli
from infra.files import atomic_output, atomic_write_json
from infra.host import made_by

REPO = pathlib.Path(__file__).resolve().parents[1]  # the checkout (default paths)
GRAVITY_M_S2 = 9.81
SAMPLE_S = 1.0e-3
SIGNALS = ("stroke_m", "pressure_a_pa", "pressure_b_pa")
#: absolute floors of the relative differences: a difference is divided by max(range, floor)
RANGE_FLOORS = {"stroke_m": 1.0e-3, "pressure_a_pa": 1.0e5, "pressure_b_pa": 1.0e5}


@dataclass(frozen=True)
class CrosscheckConfig:
    """The set-up of the cross-check (SI units; angles in rad)."""

    joint_rad: float = 0.0  # initial j2 (main-boom elevation = BOOM_ELEVATION_AT_ZERO_RAD + j2)
    payload_kg: float = 500.0  # point mass at the boom tip (jib + telescope + grapple stand-in)
    valve_flow_scale: float = 0.2  # rated flow of the cross-check valve / the forwarder's lift valve
    supply_pressure_pa: float = 24.0e6  # constant supply p_S of (b) = relief setting of (a)
    back_pressure_pa: float = 1.0e6  # pressure of the unloaded chamber at rest
    laminar_transition_pa: float = 1.0e3  # orifice regularisation of (a) (Exudyn: none)
    spool_bandwidth_hz: float = 1.0e5  # (a) spool: effectively instantaneous
    max_substep_s: float = 2.5e-4  # (a) core sub-step
    newton_iterations: int = 2  # (a) core Newton iterations per sub-step
    duration_s: float = 2.0
    valve_schedule: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.2, 0.5), (1.0, 0.0), (1.5, -0.5), (2.0, 0.0))
    exudyn_bulk_modulus_scale: float = 1.0  # multiplies the oil bulk modulus of (b) only (mismatch check)

    def __post_init__(self) -> None:
        for name in ("payload_kg", "back_pressure_pa"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)!r}")
        for name in ("supply_pressure_pa", "laminar_transition_pa", "spool_bandwidth_hz", "max_substep_s",
                     "duration_s", "exudyn_bulk_modulus_scale", "valve_flow_scale"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)!r}")
        if self.back_pressure_pa >= self.supply_pressure_pa:
            raise ValueError("back_pressure_pa must be below supply_pressure_pa")

    def valve_command(self, t_s: float) -> float:
        """Piecewise-constant valve command u(t) in [−1, 1] (positive = extend = lift)."""
        u = 0.0
        for t0, val in self.valve_schedule:
            if t_s >= t0 - 1e-9:
                u = val
        return u


# ---------------------------------------------------------------------------------------------------- parameters


def lift_cylinder_config() -> CylinderConfig:
    """The sized boom-lift cylinder of the forwarder (:func:`fidelity.crane_drives.crane_sizing`)."""
    return crane_sizing(DEFAULT_SPEC)["boom_lift"].config


def matched_cylinder_config(base: CylinderConfig, cfg: CrosscheckConfig) -> CylinderConfig:
    """``base`` with every feature that Exudyn's HydraulicActuatorSimple lacks switched off."""
    valve = replace(base.valve, rated_flow_m3_s=cfg.valve_flow_scale * base.valve.rated_flow_m3_s, meter_out_factor=1.0,
                    deadband=0.0, spool_bandwidth_hz=cfg.spool_bandwidth_hz, spool_damping=1.0,
                    laminar_transition_pa=cfg.laminar_transition_pa, spool_leakage_m3_s_pa=0.0)
    fluid = replace(base.fluid, min_modulus_fraction=1.0, cavitation_floor_pa=1.0, cavitation_transition_pa=2.0)
    friction = FrictionConfig(coulomb=0.0, static=0.0, viscous=0.0)
    return replace(base, valve=valve, fluid=fluid, friction=friction, internal_leakage_m3_s_pa=0.0,
                   end_stop=EndStopConfig(), max_substep_s=cfg.max_substep_s,
                   newton_iterations=cfg.newton_iterations)


def matched_supply_config(cfg: CrosscheckConfig) -> SupplyConfig:
    """Constant supply pressure with ample flow: relief = p_S, margin so large that the meter-in drop is
    smooth_min(margin, p_S − p_fed) ≈ p_S − p_fed, flow limit far above any demand."""
    tank = 1.0e5
    return SupplyConfig(system_pressure_pa=cfg.supply_pressure_pa, relief_pressure_pa=cfg.supply_pressure_pa,
                        margin_pressure_pa=cfg.supply_pressure_pa - tank - 1.0e5, max_flow_m3_s=10.0,
                        tank_pressure_pa=tank)


# ---------------------------------------------------------------------------------------------------- mechanics


@dataclass
class Boom:
    """One Exudyn system: ground, the main boom on its revolute joint, the two cylinder bushing markers."""

    container: exu.SystemContainer  # owns mbs
    mbs: exu.MainSystem
    body: int
    marker_base: int
    marker_rod: int
    load_n: float  # static cylinder force that holds the boom (N, along +stroke)
    offset_length_m: float  # bushing distance at zero stroke


def _plane(p: tuple[float, float, float]) -> list[float]:
    """Crane-plane point (x, ·, z) of a link frame → Exudyn (x, y, 0) with y up."""
    return [p[0], p[2], 0.0]


def static_cylinder_load_n(spec: ForwarderSpec, cfg: CrosscheckConfig) -> float:
    """Cylinder force that holds the boom + payload against gravity at ``cfg.joint_rad`` (virtual work:
    F·dL/dθ = gravity moment about the boom pivot)."""
    boom = spec.link("boom")
    e = BOOM_ELEVATION_AT_ZERO_RAD + cfg.joint_rad
    cx, cz = boom.com_m[0], boom.com_m[2]
    moment = GRAVITY_M_S2 * (boom.mass_kg * (cx * math.cos(e) - cz * math.sin(e))
                             + cfg.payload_kg * spec.geometry.boom_length_m * math.cos(e))
    d = 1e-6
    mount = spec.lift_cylinder
    dl = (cylinder_length_m(spec, mount, cfg.joint_rad + d)
          - cylinder_length_m(spec, mount, cfg.joint_rad - d)) / (2 * d)
    return moment / dl


def build_boom(spec: ForwarderSpec, cfg: CrosscheckConfig) -> Boom:
    """Ground + boom (box inertia + tip payload) on a revolute joint about z; gravity −y."""
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    g = spec.geometry
    boom = spec.link("boom")
    hx, hy, hz = boom.box_half_m
    box_mass = boom.mass_kg
    inertia = eu.InertiaCuboid(box_mass / (8 * hx * hy * hz), [2 * hx, 2 * hz, 2 * hy]).Translated(_plane(boom.com_m))
    if cfg.payload_kg > 0.0:
        inertia = inertia + eu.InertiaMassPoint(cfg.payload_kg).Translated([g.boom_length_m, 0.0, 0.0])
    pivot = [g.pillar_offset_m, g.pillar_height_m, 0.0]
    elevation = BOOM_ELEVATION_AT_ZERO_RAD + cfg.joint_rad
    ground = mbs.CreateGround(referencePosition=[0.0, 0.0, 0.0])
    body = mbs.CreateRigidBody(inertia=inertia, referencePosition=pivot,
                               referenceRotationMatrix=eu.RotationMatrixZ(elevation),
                               gravity=[0.0, -GRAVITY_M_S2, 0.0])
    mbs.CreateRevoluteJoint(itemNumbers=[ground, body], position=pivot, axis=[0.0, 0.0, 1.0])
    mount = spec.lift_cylinder
    mg = mbs.AddMarker(eu.MarkerBodyPosition(bodyNumber=ground, localPosition=_plane(mount.base_point_m)))
    mr = mbs.AddMarker(eu.MarkerBodyPosition(bodyNumber=body, localPosition=_plane(mount.rod_point_m)))
    return Boom(sc, mbs, body, mg, mr, static_cylinder_load_n(spec, cfg), mount.dead_length_m)


def _bushing_distance(mbs: exu.MainSystem, m0: int, m1: int,
                      conf: exu.ConfigurationType = exu.ConfigurationType.Current) -> tuple[float, float]:
    """Bushing distance L (m) and its rate dL/dt (m/s)."""
    p0 = np.asarray(mbs.GetMarkerOutput(m0, exu.OutputVariableType.Position, configuration=conf))
    p1 = np.asarray(mbs.GetMarkerOutput(m1, exu.OutputVariableType.Position, configuration=conf))
    v0 = np.asarray(mbs.GetMarkerOutput(m0, exu.OutputVariableType.Velocity, configuration=conf))
    v1 = np.asarray(mbs.GetMarkerOutput(m1, exu.OutputVariableType.Velocity, configuration=conf))
    d = p1 - p0
    length = float(np.linalg.norm(d))
    return length, float(np.dot(v1 - v0, d) / length)


def _settings(h_s: float, duration_s: float) -> exu.SimulationSettings:
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = int(round(duration_s / h_s))
    ti.endTime = ti.numberOfSteps * h_s
    ti.verboseMode = 0
    ti.adaptiveStep = False
    ti.automaticStepSize = False
    ti.newton.relativeTolerance = 1e-10
    ti.newton.absoluteTolerance = 1e-6
    ti.newton.maxIterations = 25
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = 1e9
    ss.show.statistics = False
    ss.show.computationTime = False
    ss.linearSolver.solverType = exu.LinearSolverType.EXUdense
    return ss


class _Recorder:
    """Samples (t, stroke, p_A, p_B, u) at the end of accepted steps that fall on the SAMPLE_S grid."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, float, float, float]] = []

    def add(self, t: float, stroke: float, pa: float, pb: float, u: float) -> None:
        k = round(t / SAMPLE_S)
        if abs(t - k * SAMPLE_S) < 1e-9:
            self.rows.append((k * SAMPLE_S, stroke, pa, pb, u))

    def arrays(self) -> dict[str, np.ndarray]:
        a = np.array(self.rows)
        return {"time_s": a[:, 0], "stroke_m": a[:, 1], "pressure_a_pa": a[:, 2], "pressure_b_pa": a[:, 3],
                "valve_command": a[:, 4]}


def run_core(cfg: CrosscheckConfig, h_s: float, spec: ForwarderSpec = DEFAULT_SPEC) -> dict:
    """System (a): the hydraulic core's force applied through a pre-step user function (explicit coupling)."""
    boom = build_boom(spec, cfg)
    mbs = boom.mbs
    cyl = matched_cylinder_config(lift_cylinder_config(), cfg)
    act = ModelCylinderActuator(cyl, matched_supply_config(cfg))
    o_force = mbs.AddObject(eu.ObjectConnectorSpringDamper(markerNumbers=[boom.marker_base, boom.marker_rod],
                                                            stiffness=0.0, damping=0.0, force=0.0))
    mbs.Assemble()
    length0, _ = _bushing_distance(mbs, boom.marker_base, boom.marker_rod, exu.ConfigurationType.Initial)
    s0 = length0 - boom.offset_length_m
    if not 0.0 < s0 < cyl.stroke_m:
        raise ValueError(f"initial stroke {s0:.4f} m is outside the cylinder's stroke [0, {cyl.stroke_m}] m")
    act.reset(act.equilibrium_state(boom.load_n, s0, cfg.back_pressure_pa))
    st = act.get_state()
    # tension-positive SpringDamper force = −(cylinder push); first step starts from the holding force
    mbs.SetObjectParameter(o_force, "force", -(st.pressure_a_pa * cyl.area_a_m2 - st.pressure_b_pa * cyl.area_b_m2))
    rec = _Recorder()
    rec.add(0.0, s0, st.pressure_a_pa, st.pressure_b_pa, cfg.valve_command(0.0))
    stop_max = [0.0]
    last = [st.pressure_a_pa, st.pressure_b_pa, 0.0]

    def pre(mbs_, t):
        t0 = t - h_s  # PreStep's t is the end of the step
        length, rate = _bushing_distance(mbs_, boom.marker_base, boom.marker_rod)
        u = cfg.valve_command(t0)
        out = act.step(u, length - boom.offset_length_m, rate, h_s)
        stop_max[0] = max(stop_max[0], abs(out.end_stop))
        last[:] = [out.pressure_a_pa, out.pressure_b_pa, u]
        mbs_.SetObjectParameter(o_force, "force", -out.force)
        return True

    def post(mbs_, t):
        length, _ = _bushing_distance(mbs_, boom.marker_base, boom.marker_rod)
        rec.add(t, length - boom.offset_length_m, last[0], last[1], cfg.valve_command(t))
        return True

    mbs.SetPreStepUserFunction(pre)
    mbs.SetPostStepUserFunction(post)
    wall = time.perf_counter()
    exu.SolveDynamic(mbs, _settings(h_s, cfg.duration_s), solverType=exu.DynamicSolverType.TrapezoidalIndex2)
    wall = time.perf_counter() - wall
    res = rec.arrays()
    res.update(step_s=h_s, wall_s=wall, load_n=boom.load_n, max_end_stop_force_n=stop_max[0],
               initial_pressure_a_pa=st.pressure_a_pa, initial_pressure_b_pa=st.pressure_b_pa)
    return res


def exudyn_actuator_parameters(cfg: CrosscheckConfig, offset_length_m: float) -> dict:
    """Keyword arguments of ObjectConnectorHydraulicActuatorSimple matching :func:`matched_cylinder_config`."""
    cyl = matched_cylinder_config(lift_cylinder_config(), cfg)
    sup = matched_supply_config(cfg)
    return dict(offsetLength=offset_length_m, strokeLength=cyl.stroke_m, chamberCrossSection0=cyl.area_a_m2,
                chamberCrossSection1=cyl.area_b_m2, hoseVolume0=cyl.hose_volume_a_m3,
                hoseVolume1=cyl.hose_volume_b_m3, actuatorDamping=0.0,
                oilBulkModulus=cyl.fluid.oil_bulk_modulus_pa, cylinderBulkModulus=cyl.fluid.cylinder_bulk_modulus_pa,
                hoseBulkModulus=cyl.fluid.hose_bulk_modulus_pa, nominalFlow=cyl.valve.meter_in_coefficient,
                systemPressure=sup.relief_pressure_pa, tankPressure=sup.tank_pressure_pa,
                useChamberVolumeChange=True)


def run_exudyn_actuator(cfg: CrosscheckConfig, h_s: float, spec: ForwarderSpec = DEFAULT_SPEC) -> dict:
    """System (b): Exudyn's HydraulicActuatorSimple, statically initialised, valve from the same schedule.

    ``cfg.exudyn_bulk_modulus_scale`` ≠ 1 scales the oil bulk modulus of (b) only (both chambers: the element
    has one oil modulus): a deliberate mismatch that the comparison must detect."""
    boom = build_boom(spec, cfg)
    mbs = boom.mbs
    par = exudyn_actuator_parameters(cfg, boom.offset_length_m)
    par["oilBulkModulus"] *= cfg.exudyn_bulk_modulus_scale
    p_back = cfg.back_pressure_pa
    n_p = mbs.AddNode(eu.NodeGenericODE1(referenceCoordinates=[0.0, 0.0], initialCoordinates=[p_back, p_back],
                                         numberOfODE1Coordinates=2))
    o_ha = mbs.AddObject(eu.HydraulicActuatorSimple(markerNumbers=[boom.marker_base, boom.marker_rod],
                                                    nodeNumbers=[n_p], valveOpening0=0.0, valveOpening1=0.0,
                                                    **par))
    mbs.Assemble()
    length0, _ = _bushing_distance(mbs, boom.marker_base, boom.marker_rod, exu.ConfigurationType.Initial)
    o_dc = mbs.AddObject(eu.DistanceConstraint(markerNumbers=[boom.marker_base, boom.marker_rod], distance=length0))
    mbs.Assemble()
    ss = _settings(h_s, cfg.duration_s)
    ss.staticSolver.constrainODE1Coordinates = True
    ss.staticSolver.verboseMode = 0
    mbs.SolveStatic(ss, updateInitialValues=True)
    f_dc = float(mbs.GetObjectOutput(o_dc, exu.OutputVariableType.Force))
    mbs.SetObjectParameter(o_dc, "activeConnector", False)
    q1 = np.asarray(mbs.systemData.GetODE1Coordinates(configuration=exu.ConfigurationType.Initial))
    i0 = mbs.GetNodeODE1Index(n_p)
    q1[i0] += f_dc / par["chamberCrossSection0"]
    mbs.systemData.SetODE1Coordinates(q1.tolist(), configuration=exu.ConfigurationType.Initial)
    p0_init, p1_init = float(q1[i0]), float(q1[i0 + 1])
    s0 = length0 - boom.offset_length_m
    rec = _Recorder()
    rec.add(0.0, s0, p0_init, p1_init, cfg.valve_command(0.0))

    def pre(mbs_, t):
        u = cfg.valve_command(t - h_s)  # same command per step as (a): the value at the start of the step
        mbs_.SetObjectParameter(o_ha, "valveOpening0", u)
        mbs_.SetObjectParameter(o_ha, "valveOpening1", -u)
        return True

    def post(mbs_, t):
        p = mbs_.GetNodeOutput(n_p, exu.OutputVariableType.Coordinates)
        rec.add(t, float(mbs_.GetObjectOutput(o_ha, exu.OutputVariableType.Distance)) - boom.offset_length_m,
                float(p[0]), float(p[1]), cfg.valve_command(t))
        return True

    mbs.SetPreStepUserFunction(pre)
    mbs.SetPostStepUserFunction(post)
    wall = time.perf_counter()
    exu.SolveDynamic(mbs, ss, solverType=exu.DynamicSolverType.TrapezoidalIndex2)
    wall = time.perf_counter() - wall
    res = rec.arrays()
    res.update(step_s=h_s, wall_s=wall, load_n=f_dc + p_back * (par["chamberCrossSection0"]
                                                               - par["chamberCrossSection1"]),
               distance_constraint_force_n=f_dc, initial_pressure_a_pa=p0_init, initial_pressure_b_pa=p1_init)
    return res


# ---------------------------------------------------------------------------------------------------- comparison


def ringing_frequency_hz(time_s: np.ndarray, signal: np.ndarray, t0_s: float, t1_s: float) -> float:
    """Mean frequency (Hz) of the oscillation of ``signal`` in [t0, t1] from its upward crossings of the
    window's mean (the level it rings about); nan with fewer than two crossings."""
    m = (time_s >= t0_s) & (time_s <= t1_s)
    t, x = time_s[m], signal[m] - signal[m].mean()
    up = np.nonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))[0]
    if len(up) < 2:
        return float("nan")
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return float((len(tc) - 1) / (tc[-1] - tc[0]))


def compare(a: dict, b: dict) -> dict:
    """Max and RMS of a − b per signal, absolute and relative to max(range of b, floor)."""
    if len(a["time_s"]) != len(b["time_s"]) or np.abs(a["time_s"] - b["time_s"]).max() > 1e-9:
        raise ValueError("the two runs are not sampled at the same times")
    res = {}
    for k in SIGNALS:
        d = a[k] - b[k]
        scale = max(float(np.ptp(b[k])), RANGE_FLOORS[k])
        res[k] = {"range": float(np.ptp(b[k])), "range_floor": RANGE_FLOORS[k], "max_abs": float(np.abs(d).max()),
                  "rms_abs": float(np.sqrt(np.mean(d * d))), "max_rel": float(np.abs(d).max() / scale),
                  "rms_rel": float(np.sqrt(np.mean(d * d)) / scale),
                  "time_of_max_s": float(a["time_s"][int(np.argmax(np.abs(d)))])}
    return res


def ringing(run: dict, cfg: CrosscheckConfig) -> dict:
    """Ringing frequencies (Hz) of p_A, p_B and stroke after the valve closes at the end of the lift."""
    t_close = next(t for t, u in cfg.valve_schedule if t > 0.0 and u == 0.0)
    t_next = next(t for t, _u in cfg.valve_schedule if t > t_close)
    return {k: ringing_frequency_hz(run["time_s"], run[k], t_close, t_next) for k in SIGNALS}


def crosscheck(cfg: CrosscheckConfig, h_s: float, fine_h_s: float | None = None) -> dict:
    """Run (a) and (b) at ``h_s`` (and at ``fine_h_s`` when given) and compare them; arrays under 'runs'."""
    runs = {"core": run_core(cfg, h_s), "exudyn": run_exudyn_actuator(cfg, h_s)}
    if fine_h_s is not None:
        runs["core_fine"] = run_core(cfg, fine_h_s)
        runs["exudyn_fine"] = run_exudyn_actuator(cfg, fine_h_s)
    pairs = {"core_vs_exudyn": ("core", "exudyn")}
    if fine_h_s is not None:
        pairs.update(core_fine_vs_exudyn_fine=("core_fine", "exudyn_fine"), core_vs_exudyn_fine=("core", "exudyn_fine"),
                     core_vs_core_fine=("core", "core_fine"), exudyn_vs_exudyn_fine=("exudyn", "exudyn_fine"))
    return {"runs": runs, "differences": {n: compare(runs[x], runs[y]) for n, (x, y) in pairs.items()},
            "ringing_hz": {n: ringing(r, cfg) for n, r in runs.items()}}


# ---------------------------------------------------------------------------------------------------- outputs


def _machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "exudyn": exu.__version__}


def write_plot(result: dict, cfg: CrosscheckConfig, path: pathlib.Path) -> None:
    """Stroke, p_A and p_B vs time, (a) core vs (b) Exudyn, with the valve command."""
    import matplotlib  # function-local: matplotlib costs ~0.5 s to import and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result["runs"]
    a, b = runs["core"], runs.get("exudyn_fine", runs["exudyn"])
    la = f"(a) hydraulic core, h = {a['step_s'] * 1e3:g} ms"
    lb = f"(b) Exudyn HydraulicActuatorSimple, h = {b['step_s'] * 1e3:g} ms"
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True, gridspec_kw={"height_ratios": [1, 2, 2, 2]})
    axes[0].plot(a["time_s"], a["valve_command"], "k")
    axes[0].set_ylabel("valve u [-]")
    diff = result["differences"]["core_vs_exudyn_fine" if "exudyn_fine" in runs else "core_vs_exudyn"]
    for ax, k, scale, unit in ((axes[1], "stroke_m", 1e3, "mm"), (axes[2], "pressure_a_pa", 1e-6, "MPa"),
                               (axes[3], "pressure_b_pa", 1e-6, "MPa")):
        ax.plot(b["time_s"], b[k] * scale, color="tab:orange", lw=2.2, label=lb)
        ax.plot(a["time_s"], a[k] * scale, color="tab:blue", lw=1.0, label=la)
        d = diff[k]
        ax.set_ylabel(f"{k.split('_')[0] if k == 'stroke_m' else k.replace('_pa', '')} [{unit}]")
        ax.set_title(f"{k}: RMS diff {100 * d['rms_rel']:.2f} %, max {100 * d['max_rel']:.2f} % of range",
                     fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="upper left")
    axes[3].axhline(cfg.supply_pressure_pa * 1e-6, color="gray", ls=":", lw=1)
    axes[2].axhline(cfg.supply_pressure_pa * 1e-6, color="gray", ls=":", lw=1, label="supply p_S")
    axes[2].legend(fontsize=8, loc="upper left")
    axes[3].set_xlabel("time [s]")
    fig.suptitle("Boom-lift cylinder: hydraulic core vs Exudyn HydraulicActuatorSimple (matched parameters)",
                 fontsize=10)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def summary(result: dict, cfg: CrosscheckConfig) -> dict:
    """The JSON document: set-up, switched-off features, initial states, differences, ringing, timings."""
    runs = result["runs"]
    cyl = matched_cylinder_config(lift_cylinder_config(), cfg)
    sup = matched_supply_config(cfg)
    return {
        "benchmark": "hydraulic_crosscheck", **made_by(),
        "machine": _machine(),
        "setup": {
            "crosscheck_config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
            "cylinder": {"bore_m": cyl.bore_m, "rod_m": cyl.rod_m, "stroke_m": cyl.stroke_m,
                         "area_a_m2": cyl.area_a_m2, "area_b_m2": cyl.area_b_m2,
                         "hose_volume_a_m3": cyl.hose_volume_a_m3, "hose_volume_b_m3": cyl.hose_volume_b_m3,
                         "rated_flow_m3_s": cyl.valve.rated_flow_m3_s,
                         "rated_pressure_drop_pa": cyl.valve.rated_pressure_drop_pa},
            "exudyn_parameters": exudyn_actuator_parameters(cfg, DEFAULT_SPEC.lift_cylinder.dead_length_m),
            "supply": {"relief_pressure_pa": sup.relief_pressure_pa, "margin_pressure_pa": sup.margin_pressure_pa,
                       "max_flow_m3_s": sup.max_flow_m3_s, "tank_pressure_pa": sup.tank_pressure_pa},
            "switched_off_in_core": {
                "spool_dynamics": f"spool_bandwidth_hz={cyl.valve.spool_bandwidth_hz:g}, damping 1, deadband 0",
                "air_release": "min_modulus_fraction=1 (phi = 1), cavitation floor 1 Pa",
                "load_sensing": "margin = p_S - p_T - 0.1 MPa: meter-in drop = smooth_min(margin, p_S - p_fed)",
                "pump_flow_limit": f"max_flow_m3_s={sup.max_flow_m3_s:g}",
                "friction": "coulomb = static = viscous = 0",
                "leakage": "internal 0, spool 0",
                "orifice": f"meter_out_factor=1, laminar_transition_pa={cyl.valve.laminar_transition_pa:g}",
                "relief": "relief = p_S (the supply of (b)); chamber pressures stay below it",
                "end_stops": "cannot be switched off (stiffness > 0): inactive inside the stroke, max force recorded",
            },
        },
        "initial": {n: {k: r[k] for k in ("load_n", "initial_pressure_a_pa", "initial_pressure_b_pa")}
                    for n, r in runs.items()},
        "max_end_stop_force_n": {n: r["max_end_stop_force_n"] for n, r in runs.items() if "max_end_stop_force_n" in r},
        "peak_pressure_pa": {n: float(max(r["pressure_a_pa"].max(), r["pressure_b_pa"].max()))
                             for n, r in runs.items()},
        "min_pressure_pa": {n: float(min(r["pressure_a_pa"].min(), r["pressure_b_pa"].min())) for n, r in runs.items()},
        "final_stroke_m": {n: float(r["stroke_m"][-1]) for n, r in runs.items()},
        "differences": result["differences"],
        "ringing_hz": result["ringing_hz"],
        "step_s": {n: r["step_s"] for n, r in runs.items()},
        "wall_s": {n: r["wall_s"] for n, r in runs.items()},
    }


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = cli.ArgumentParser(prog="python benchmarks/hydraulic_crosscheck.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=pathlib.Path, default=REPO / "out" / "hydraulic_crosscheck.json")
    ap.add_argument("--png", type=pathlib.Path, default=REPO / "out" / "hydraulic_crosscheck.png")
    ap.add_argument("--h-ms", type=cli.positive_float, default=1.0, help="solver / coupling step of both systems (ms)")
    ap.add_argument("--fine-h-ms", type=cli.positive_float, default=0.1,
                    help="finer step for the convergence runs (ms)")
    args = ap.parse_args(argv)
    with cli.refusing():
        for name in ("h_ms", "fine_h_ms"):
            v = getattr(args, name)
            if v > SAMPLE_S * 1e3 or abs(SAMPLE_S * 1e3 / v - round(SAMPLE_S * 1e3 / v)) > 1e-9:
                raise cli.CliError(f"--{name.replace('_', '-')} must divide {SAMPLE_S * 1e3:g} ms, got {v!r}")
        if args.json.resolve() == args.png.resolve():
            raise cli.CliError(f"--json and --png are the same file: {args.json}")
        cli.refuse_unwritable_file(args.json, "--json")
        cli.refuse_unwritable_file(args.png, "--png")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    cfg = CrosscheckConfig()
    result = crosscheck(cfg, args.h_ms * 1e-3, args.fine_h_ms * 1e-3)
    doc = summary(result, cfg)
    for path in (args.json, args.png):
        path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, doc)
    write_plot(result, cfg, args.png)
    for name, d in doc["differences"].items():
        print(name, "  ".join(f"{k}: rms {100 * v['rms_rel']:.2f} % max {100 * v['max_rel']:.2f} %"
                              for k, v in d.items()))
    print("ringing Hz", {n: round(r["pressure_a_pa"], 2) for n, r in doc["ringing_hz"].items()})
    print(f"wrote {args.json} and {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
