"""Per-coupling-step cost of the contact's link kinematics and joint forces: Exudyn's own API vs the compiled C.

Once per coupling step the penalty contact needs the world pose and velocity (R, origin, v, ω) of the grapple and
the two jaws, and turns the contact wrenches on those links into generalized joint forces. The hot path computes
both in C (``fwd_link_states``: forward kinematics of the nine-link tree; ``fwd_joint_forces``: Jᵀ·(F, T)), inside
the one compiled coupling call. This script measures, on one world 1 s into a scripted goal trajectory (the log
lying under the grapple), what each way costs per step (µs of wall time):

* link states from Exudyn: four ``GetMarkerOutput`` reads per link on ``MarkerKinematicTreeRigid`` (the reference
  path), one ``ComputeItem(marker, Kinematics)`` per link, or homogeneous transformation + velocity + angular
  velocity per link; from C: ``fwd_link_states`` (all nine links) through ctypes;
* joint forces through Exudyn: the tree's own ``linkForces``/``linkTorques`` (two parameter writes; Exudyn 1.13.6
  applies them as the opposite wrench about the world origin, so (F at the link origin o, T) is passed as
  (−F, −(T + o×F)): tests/exudyn/test_exudyn_kinematics.py), six ``LoadForceVector`` /
  ``LoadTorqueVector`` on the link markers (six parameter writes), or the markers' position/rotation Jacobians
  from ``ComputeItem`` and Jᵀ·(F, T) in numpy; from C: ``fwd_joint_forces`` through ctypes.

A load changes the solver's work too: each variant with loads runs the scripted goal trajectory in lockstep with a
baseline world (one control period of each in turn, ``--repeat`` times, tiny constant wrenches so the Newton
iterations are the same); the difference of the summed best control periods is its in-solver cost. The ctypes
figures include the Python call overhead, which the compiled coupling does not pay (it calls both functions inside
C). The budget is one coupling step at the goal real-time factor (2 ms at 20× = 100 µs).

    python benchmarks/exudyn_kinematics.py [--backend hydraulic] [--seconds 2] [--repeat 15] [--calls 1000]
        [--json out/exudyn_kinematics.json] [--force]
"""

from __future__ import annotations

import ctypes
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np

from fidelity.exudyn._compiled import build
from fidelity.exudyn.actuation import ACTIVE_INDEX
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import ExudynWorld
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.task import TaskConfig
from infra import cli
from infra.cli import (
    ArgumentParser,
    positive_float,
    positive_int,
    refuse_existing_output,
    refuse_step,
    refusing,
)
from infra.files import atomic_write_json
from infra.host import provenance

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)
BACKENDS = ("ideal", "hydraulic", "fmu")
GOAL_REAL_TIME_FACTOR = 20.0
TINY_WRENCH = 1e-6  # N, N m: loads present in the solver without changing its iterations
SOLVER_VARIANTS = ("baseline", "link_forces", "marker_loads")


def start_pose() -> tuple[np.ndarray, np.ndarray]:
    """Crane joints (9, spec convention) with the grapple above the log, and the log pose (7) lying under it."""
    q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
    return q, np.array([4.0, 0.0, DEFAULT_SPEC.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0])


def scripted_goal(q: np.ndarray, t_s: float) -> np.ndarray:
    """Active joint goals (7, spec convention) at time ``t_s``: slow sines around the start pose ``q`` (9)."""
    amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
    return q[list(ACTIVE_INDEX)] + amp * np.sin(2 * np.pi * 0.1 * t_s)


def drive_lockstep(worlds: dict[str, ExudynWorld], seconds: float) -> dict[str, np.ndarray]:
    """Reset every world to :func:`start_pose` and follow :func:`scripted_goal` for ``seconds`` of simulated time,
    one control period of each world in turn; returns the wall time (s) of every control period of every world (a
    burst of load on a shared machine hits one period of one world, not a whole run). RuntimeError on a solver
    failure."""
    q, log_pose = start_pose()
    for w in worlds.values():
        w.reset(q, log_pose)
    dt = next(iter(worlds.values())).control_dt_s
    n = int(round(seconds / dt))
    walls = {v: np.zeros(n) for v in worlds}
    for k in range(n):
        goal = scripted_goal(q, k * dt)
        for v, w in worlds.items():
            w.set_goal(goal)
            t0 = time.perf_counter()
            ok = w.step()
            walls[v][k] = time.perf_counter() - t0
            if not ok:
                raise RuntimeError(f"{v}: solver failed at {k * dt:.2f} s: {w.error}")
    return walls


def per_call_us(fn: Callable[[], object], calls: int, repeat: int) -> dict:
    """Wall time of one ``fn()`` in µs: min and median over ``repeat`` loops of ``calls`` calls."""
    fn()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        runs.append((time.perf_counter() - t0) / calls * 1e6)
    return {"min_us": min(runs), "median_us": statistics.median(runs)}


def make_world(backend: str, step_s: float, variant: str) -> tuple[ExudynWorld, list[tuple[int, int]]]:
    """A world with the compiled hot path; ``variant`` adds the Exudyn-side loads on the contact links. Returns the
    world and its marker loads (empty unless ``variant`` is ``marker_loads``)."""
    world = ExudynWorld(DEFAULT_SPEC, make_sim_config(backend, contact=True, step_s=step_s))
    if world.coupling is None:
        raise RuntimeError("the compiled hot path is not available (no C compiler?)")
    m = world.model
    links = list(m.contact.links)
    loads: list[tuple[int, int]] = []
    if variant == "link_forces":
        f = np.zeros((len(m.frames), 3))
        f[links] = TINY_WRENCH
        m.mbs.SetObjectParameter(m.oKT, "linkForces", exu.Vector3DList(f.tolist()))
        m.mbs.SetObjectParameter(m.oKT, "linkTorques", exu.Vector3DList(f.tolist()))
    elif variant == "marker_loads":
        loads = add_marker_loads(m, links)
    return world, loads


def add_marker_loads(m, links: list[int]) -> list[tuple[int, int]]:
    """A world-frame force and torque load on each contact link's origin marker (tiny constant vectors);
    re-assembles the system. Returns (force load, torque load) per link."""
    loads = []
    for k in links:
        mk = m.mLinks[k]
        lf = m.mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, loadVector=[TINY_WRENCH] * 3, bodyFixed=False))
        lt = m.mbs.AddLoad(eii.LoadTorqueVector(markerNumber=mk, loadVector=[TINY_WRENCH] * 3, bodyFixed=False))
        loads.append((lf, lt))
    m.mbs.Assemble()
    return loads


def solver_costs(backend: str, step_s: float, seconds: float, repeat: int) -> dict:
    """Wall time per coupling step (µs) of the baseline world and of the two load variants, run in lockstep
    ``repeat`` times: ``step_min_us`` sums each control period's best over the runs (the unloaded figure on a
    shared machine), ``step_median_us`` is the median run; extra = variant − baseline of the former."""
    worlds = {v: make_world(backend, step_s, v)[0] for v in SOLVER_VARIANTS}
    runs = [drive_lockstep(worlds, seconds) for _ in range(repeat)]
    for w in worlds.values():
        w.close()
    n_steps = len(runs[0]["baseline"]) * round(worlds["baseline"].control_dt_s / step_s)
    best = {v: float(np.min([r[v] for r in runs], axis=0).sum()) / n_steps * 1e6 for v in SOLVER_VARIANTS}
    median = {v: statistics.median(float(r[v].sum()) for r in runs) / n_steps * 1e6 for v in SOLVER_VARIANTS}
    return {v: {"step_min_us": best[v], "step_median_us": median[v], "extra_per_step_us": best[v] - best["baseline"]}
            for v in SOLVER_VARIANTS}


def call_costs(backend: str, step_s: float, warmup_s: float, calls: int, repeat: int) -> dict:
    """Per-step cost (µs) of each way to get the contact links' states and joint forces, at the state reached
    after ``warmup_s`` of the scripted trajectory; with the largest difference of each Exudyn way from the C."""
    world, loads = make_world(backend, step_s, "marker_loads")
    drive_lockstep({"calls": world}, warmup_s)
    m, cp, lib = world.model, world.coupling, build.load()
    mbs, ovt, cit = m.mbs, exu.OutputVariableType, exu.ComputeItemType
    sd = mbs.systemData
    coords = np.ascontiguousarray(sd.GetODE2Coordinates(), dtype=float)
    coords_t = np.ascontiguousarray(sd.GetODE2Coordinates_t(), dtype=float)
    cp.evaluate(coords, coords_t, step_s)
    links = list(m.contact.links)
    markers = [m.mLinks[k] for k in links]
    n = len(m.frames)
    ls = np.zeros((n, 18))
    tree = ctypes.byref(cp.tree)
    q, qd = cp.q.copy(), cp.qd.copy()

    q_p, qd_p, ls_p = q.ctypes.data, qd.ctypes.data, ls.ctypes.data

    def c_link_states() -> None:
        lib.fwd_link_states(tree, q_p, qd_p, ls_p)

    def marker_outputs() -> list:
        return [(np.asarray(mbs.GetMarkerOutput(mk, ovt.RotationMatrix)).reshape(3, 3),
                 np.asarray(mbs.GetMarkerOutput(mk, ovt.Position)), np.asarray(mbs.GetMarkerOutput(mk, ovt.Velocity)),
                 np.asarray(mbs.GetMarkerOutput(mk, ovt.AngularVelocity))) for mk in markers]

    def compute_item_kinematics() -> list:
        out = []
        for mk in markers:
            d = mbs.ComputeItem(mk, cit.Kinematics)
            r = d["rotationMatrix"]
            out.append((r, d["position"], d["velocity"], r @ d["angularVelocityLocal"]))
        return out

    def homogeneous_transformation() -> list:
        out = []
        for mk in markers:
            h = np.asarray(mbs.GetMarkerOutput(mk, ovt.HomogeneousTransformation))
            out.append((h[:3, :3], h[:3, 3], np.asarray(mbs.GetMarkerOutput(mk, ovt.Velocity)),
                        np.asarray(mbs.GetMarkerOutput(mk, ovt.AngularVelocity))))
        return out

    c_link_states()
    link_ways = {"marker_outputs": marker_outputs, "compute_item_kinematics": compute_item_kinematics,
                 "homogeneous_transformation": homogeneous_transformation}
    states = {}
    for name, fn in link_ways.items():
        got = fn()
        diff = max(float(np.abs(np.concatenate([np.ravel(x) for x in st]) - ls[k]).max())
                   for k, st in zip(links, got))
        states[name] = {**per_call_us(fn, calls, repeat), "max_abs_difference_from_c": diff}
    states["compiled_fwd_link_states"] = per_call_us(c_link_states, calls, repeat)

    rng = np.random.default_rng(0)
    wrench = np.ascontiguousarray(rng.standard_normal((len(links), 6)) * np.r_[[1e3] * 3, [1e2] * 3])
    link_index = np.array(links, dtype=np.int32)
    tau = np.zeros(n)

    nw, li_p, wr_p, tau_p = len(links), link_index.ctypes.data, wrench.ctypes.data, tau.ctypes.data

    def c_joint_forces() -> None:
        lib.fwd_joint_forces(tree, ls_p, nw, li_p, wr_p, tau_p)

    def c_call_overhead() -> None:  # no wrench: only the ctypes call and zeroing tau
        lib.fwd_joint_forces(tree, ls_p, 0, li_p, wr_p, tau_p)

    # the Exudyn writes get their arguments ready-made (the cheapest case for Exudyn): the tree's link wrenches
    # in the convention Exudyn applies them in (see the docstring), the marker loads' vectors
    lf, lt = np.zeros((n, 3)), np.zeros((n, 3))
    lf[links] = -wrench[:, :3]
    lt[links] = -(wrench[:, 3:] + np.cross(ls[links, 9:12], wrench[:, :3]))
    lf_list, lt_list = lf.tolist(), lt.tolist()
    vectors = [(lf_, lt_, w[:3].tolist(), w[3:].tolist()) for (lf_, lt_), w in zip(loads, wrench)]

    def kinematic_tree_link_forces() -> None:
        mbs.SetObjectParameter(m.oKT, "linkForces", exu.Vector3DList(lf_list))
        mbs.SetObjectParameter(m.oKT, "linkTorques", exu.Vector3DList(lt_list))

    def marker_loads() -> None:
        for load_f, load_t, f, t in vectors:
            mbs.SetLoadParameter(load_f, "loadVector", f)
            mbs.SetLoadParameter(load_t, "loadVector", t)

    def marker_jacobians() -> np.ndarray:
        g = np.zeros(n)
        for mk, w in zip(markers, wrench):
            g += np.asarray(mbs.ComputeItem(mk, cit.PositionJacobian)).T @ w[:3]
            g += np.asarray(mbs.ComputeItem(mk, cit.RotationJacobian)).T @ w[3:]
        return m.sign * g

    c_joint_forces()
    forces = {"kinematic_tree_link_forces": per_call_us(kinematic_tree_link_forces, calls, repeat),
              "marker_loads": per_call_us(marker_loads, calls, repeat),
              "marker_jacobians": {**per_call_us(marker_jacobians, calls, repeat),
                                   "max_abs_difference_from_c": float(np.abs(marker_jacobians() - tau).max()),
                                   "max_abs_joint_force": float(np.abs(tau).max())},
              "compiled_fwd_joint_forces": per_call_us(c_joint_forces, calls, repeat),
              "ctypes_call_overhead": per_call_us(c_call_overhead, calls, repeat)}
    coupling = per_call_us(lambda: cp.evaluate(coords, coords_t, step_s), calls, repeat)
    world.close()
    return {"link_states": states, "joint_forces": forces, "compiled_coupling_call": coupling,
            "links": links, "link_tested": bool(cp.out[61])}


def summarize(calls: dict, solver: dict, budget_us: float) -> dict:
    """Per-step totals of the cheapest Exudyn way and of the C, their budget shares and the step they project."""
    st, fo = calls["link_states"], calls["joint_forces"]
    exu_states = min((k for k in st if not k.startswith("compiled")), key=lambda k: st[k]["min_us"])
    force_total = {"kinematic_tree_link_forces": fo["kinematic_tree_link_forces"]["min_us"]
                   + max(solver["link_forces"]["extra_per_step_us"], 0.0),
                   "marker_loads": fo["marker_loads"]["min_us"] + max(solver["marker_loads"]["extra_per_step_us"], 0.0),
                   "marker_jacobians": fo["marker_jacobians"]["min_us"]}
    exu_forces = min(force_total, key=force_total.get)
    c_states, c_forces = st["compiled_fwd_link_states"]["min_us"], fo["compiled_fwd_joint_forces"]["min_us"]
    step = solver["baseline"]["step_min_us"]
    out = {"budget_per_step_us": budget_us, "baseline_step_us": step,
           "joint_force_ways_per_step_us": force_total,
           "exudyn_link_states": {"way": exu_states, "per_step_us": st[exu_states]["min_us"]},
           "exudyn_joint_forces": {"way": exu_forces, "per_step_us": force_total[exu_forces]},
           "compiled_link_states_per_step_us": c_states, "compiled_joint_forces_per_step_us": c_forces,
           "ctypes_call_overhead_us": fo["ctypes_call_overhead"]["min_us"]}
    for part, e_us, c_us in (("link_states", st[exu_states]["min_us"], c_states),
                             ("joint_forces", force_total[exu_forces], c_forces)):
        projected = step - c_us + e_us
        out[part] = {"exudyn_share_of_budget": e_us / budget_us, "compiled_share_of_budget": c_us / budget_us,
                     "projected_step_with_exudyn_us": projected, "exudyn_fits_budget": projected <= budget_us}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = ArgumentParser(prog="python benchmarks/exudyn_kinematics.py", description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=BACKENDS, default="hydraulic", help="actuator back-end of the world")
    ap.add_argument("--step", type=positive_float, default=2e-3, help="Exudyn step = coupling step (s)")
    ap.add_argument("--seconds", type=positive_float, default=2.0, help="simulated seconds per solver run")
    ap.add_argument("--repeat", type=positive_int, default=15, help="solver runs / call loops per variant")
    ap.add_argument("--calls", type=positive_int, default=1000, help="calls per timing loop")
    ap.add_argument("--warmup", type=positive_float, default=1.0, help="simulated seconds before the call timings")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "exudyn_kinematics.json", help="result file")
    ap.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    args = ap.parse_args(argv)
    with refusing():
        refuse_existing_output(args.json, "--json", args.force)
        refuse_step(args.step, TaskConfig().control_dt_s)
    if build.load() is None:
        raise SystemExit("error: the compiled hot path is not available (no C compiler found)")
    load_before = os.getloadavg()
    calls = call_costs(args.backend, args.step, args.warmup, args.calls, args.repeat)
    solver = solver_costs(args.backend, args.step, args.seconds, args.repeat)
    budget_us = args.step / GOAL_REAL_TIME_FACTOR * 1e6
    summary = summarize(calls, solver, budget_us)
    result = {"backend": args.backend, "contact": True, "step_s": args.step, "seconds": args.seconds,
              "repeat": args.repeat, "calls": args.calls, "warmup_s": args.warmup,
              "goal_real_time_factor": GOAL_REAL_TIME_FACTOR, "exudyn_version": exu.__version__,
              "calls_per_step": calls, "solver_per_step": solver, "summary": summary,
              **provenance("cpu"), "load_average": {"before": load_before, "after": os.getloadavg()},
              "note": "µs of wall time per 2 ms coupling step, one process; call figures: min/median over `repeat` "
                      "loops of `calls` calls at one state; solver figures: best of `repeat` runs of the scripted "
                      "goal trajectory, extra = variant − baseline; ctypes figures include the Python call overhead"}
    s = summary
    print(f"budget {budget_us:.0f} µs/step; baseline step {s['baseline_step_us']:.1f} µs")
    print(f"link states : Exudyn {s['exudyn_link_states']['way']} {s['exudyn_link_states']['per_step_us']:.1f} µs, "
          f"C {s['compiled_link_states_per_step_us']:.2f} µs")
    print(f"joint forces: Exudyn {s['exudyn_joint_forces']['way']} {s['exudyn_joint_forces']['per_step_us']:.1f} µs, "
          f"C {s['compiled_joint_forces_per_step_us']:.2f} µs")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, result)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    cli.run_main(main)
