"""Real-time factor per core of the Exudyn forwarder for the ``ideal``, ``hydraulic`` and ``fmu`` back-ends, with and
without log contact, on the compiled and the reference hot path.

Each case is one world per process: the crane driven by a scripted sinusoidal goal trajectory through the servo
layer, the log lying under the grapple (contact runs); RTF = simulated time / wall time. ``--workers N`` runs N
copies of every case at the same time in N processes, each pinned to its own core (``os.sched_setaffinity``), so the
figures are per core of a loaded machine (every core busy with one world); each case reports the RTF of the slowest
and the median worker. ``--repeat`` runs each case several times and keeps each worker's best run (shared
machines; the repeats go round the cases). One world of each back-end is built in the parent first, so first-use
builds happen once. ``hot_path``: ``compiled`` (``fidelity/exudyn/_compiled``, the default) or ``reference`` (the
numpy/Python code of the same equations). A back-end that fails to build or to step is recorded with its error and
the run goes on. ``fmu_to_hydraulic_wall_ratio``: the FMU back-end's wall time over the hydraulic back-end's
(median workers, compiled hot path, same contact setting).

    python benchmarks/exudyn_throughput.py [--seconds 5] [--repeat 1] [--workers 1] [--backends ideal hydraulic fmu]
        [--json out/exudyn_throughput.json] [--force]
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import statistics
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from fidelity.exudyn.actuation import ACTIVE_INDEX
from fidelity.exudyn.env import make_sim_config
from fidelity.exudyn.sim import HOT_PATHS, ExudynWorld
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.task import TaskConfig
from infra import cli
from infra.cli import (
    ArgumentParser,
    CliError,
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
GOAL_FMU_TO_HYDRAULIC_WALL_RATIO = 1.5
BARRIER_TIMEOUT_S = 900.0  # a worker that takes longer to reach the next case is taken as lost


def measure(backend: str, contact: bool, seconds: float, step_s: float, hot_path: str = "compiled") -> dict:
    """One run of one case in this process: wall time and RTF of ``seconds`` of the scripted trajectory. A world
    that cannot be built or stepped gives a row with its ``error``."""
    row = {"backend": backend, "contact": contact, "hot_path": hot_path, "step_s": step_s, "simulated_s": 0.0,
           "wall_s": None, "real_time_factor": None, "completed": False, "error": None}
    spec = DEFAULT_SPEC
    try:
        world = ExudynWorld(spec, replace(make_sim_config(backend, contact=contact, step_s=step_s), hot_path=hot_path))
    except Exception as exc:  # a back-end that cannot be built: record it and go on
        row["error"] = f"build: {type(exc).__name__}: {exc}"
        return row
    try:
        if hot_path == "compiled" and world.coupling is None:
            row["hot_path"] = "reference"  # no C compiler: the world runs the reference path
        q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])
        q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])
        world.reset(q, np.array([4.0, 0.0, spec.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
        dt = world.control_dt_s
        n = int(round(seconds / dt))
        amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
        q0 = q[list(ACTIVE_INDEX)]
        ok_steps = 0
        t0 = time.perf_counter()
        for k in range(n):
            world.set_goal(q0 + amp * np.sin(2 * np.pi * 0.1 * k * dt))
            if not world.step():
                row["error"] = f"step: {world.error}"
                break
            ok_steps += 1
        wall = time.perf_counter() - t0
        row.update(simulated_s=ok_steps * dt, wall_s=wall, completed=ok_steps == n,
                   real_time_factor=ok_steps * dt / wall if wall > 0 and ok_steps else None)
    except Exception as exc:  # a back-end that fails while stepping: record it and go on
        row["error"] = f"run: {type(exc).__name__}: {exc}"
    finally:
        try:
            world.close()
        except Exception as exc:
            row["error"] = row["error"] or f"close: {type(exc).__name__}: {exc}"
    return row


def build_once(backends: list[str], step_s: float) -> dict[str, str | None]:
    """Build (and close) one world of each back-end in this process before the workers start, so that what is built
    on first use (the compiled libraries, the reference FMU) is built once and not by every worker at the same time.
    Returns the build error per back-end (None: built)."""
    errors: dict[str, str | None] = {}
    for backend in backends:
        try:
            ExudynWorld(DEFAULT_SPEC, make_sim_config(backend, contact=True, step_s=step_s)).close()
            errors[backend] = None
        except Exception as exc:  # the workers record it per case as well
            errors[backend] = f"{type(exc).__name__}: {exc}"
    return errors


def best_run(runs: list[dict]) -> dict:
    """The fastest completed run (else the first), with the number of runs."""
    done = [r for r in runs if r["completed"] and r["real_time_factor"]]
    best = max(done, key=lambda r: r["real_time_factor"]) if done else runs[0]
    return {**best, "runs": len(runs)}


def _worker(index: int, core: int | None, cases: list[tuple], seconds: float, step_s: float, repeat: int, barrier,
            results) -> None:
    """Worker process: pinned to ``core``; every run of every case starts together with the other workers'. The
    repeats go round the cases (case 1, 2, …, then 1, 2, … again), so a slow phase of a shared machine slows one
    run of several cases rather than every run of one."""
    try:
        if core is not None:
            os.sched_setaffinity(0, {core})
        runs: list[list[dict]] = [[] for _ in cases]
        for _ in range(repeat):
            for c, (backend, contact, hot_path) in enumerate(cases):
                together = True
                try:
                    barrier.wait(BARRIER_TIMEOUT_S)
                except threading.BrokenBarrierError:
                    together = False  # another worker was lost: the runs no longer start together
                r = measure(backend, contact, seconds, step_s, hot_path)
                r["simultaneous"] = together
                runs[c].append(r)
        results.put((index, core, [best_run(r) for r in runs], None))
    except BaseException:
        results.put((index, core, None, traceback.format_exc()))


def run_workers(cases: list[tuple], workers: int, seconds: float, step_s: float, repeat: int) -> list[dict]:
    """Every case in ``workers`` pinned processes at once; one entry per worker: core, rows (one per case), error."""
    cores = sorted(os.sched_getaffinity(0))
    ctx = mp.get_context("spawn")  # fresh interpreters: no state forked from this process
    barrier, results = ctx.Barrier(workers), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(i, cores[i], cases, seconds, step_s, repeat, barrier, results),
                         daemon=True) for i in range(workers)]
    for p in procs:
        p.start()
    out: dict[int, dict] = {}
    while len(out) < workers:
        try:
            index, core, rows, error = results.get(timeout=1.0)
            out[index] = {"worker": index, "core": core, "rows": rows, "error": error}
        except queue.Empty:
            if not any(p.is_alive() for p in procs) and results.empty():
                break
    for p in procs:
        p.join(timeout=10.0)
    for i, p in enumerate(procs):
        if i not in out:
            out[i] = {"worker": i, "core": cores[i], "rows": None,
                      "error": f"worker process exited with code {p.exitcode} before reporting"}
    return [out[i] for i in range(workers)]


def aggregate(cases: list[tuple], per_worker: list[dict]) -> list[dict]:
    """One result per case: each worker's best run and the per-core RTF (min / median over the workers)."""
    out = []
    for c, (backend, contact, hot_path) in enumerate(cases):
        runs = []
        for w in per_worker:
            if w["rows"] is None:
                runs.append({"core": w["core"], "completed": False, "real_time_factor": None, "wall_s": None,
                             "error": w["error"]})
            else:
                runs.append({"core": w["core"], **{k: w["rows"][c][k] for k in (
                    "hot_path", "simulated_s", "wall_s", "real_time_factor", "completed", "error", "runs",
                    "simultaneous")}})
        rtf = [r["real_time_factor"] for r in runs if r["completed"] and r["real_time_factor"]]
        walls = [r["wall_s"] for r in runs if r["completed"] and r["wall_s"]]
        errors = sorted({str(r["error"]) for r in runs if r["error"]})
        used = {r.get("hot_path") for r in runs if r.get("hot_path")}
        out.append({"backend": backend, "contact": contact,
                    "hot_path": used.pop() if len(used) == 1 else hot_path,
                    "completed": len(rtf) == len(runs),
                    "real_time_factor_per_core_min": min(rtf) if rtf else None,
                    "real_time_factor_per_core_median": statistics.median(rtf) if rtf else None,
                    "wall_s_median": statistics.median(walls) if walls else None,
                    "error": "; ".join(errors) or None, "workers": runs})
    return out


def fmu_to_hydraulic_wall_ratio(rows: list[dict]) -> dict:
    """FMU wall / hydraulic wall (median workers, compiled hot path, completed runs) per contact setting."""
    def wall(backend: str, contact: bool) -> float | None:
        for r in rows:
            if (r["backend"], r["contact"], r["hot_path"]) == (backend, contact, "compiled") and r["completed"]:
                return r["wall_s_median"]
        return None

    out = {}
    for contact in (False, True):
        f, h = wall("fmu", contact), wall("hydraulic", contact)
        out["contact" if contact else "no_contact"] = f / h if f and h else None
    return out


def main(argv: list[str] | None = None) -> None:
    ap = ArgumentParser(prog="python benchmarks/exudyn_throughput.py", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=positive_float, default=5.0, help="simulated seconds per case")
    ap.add_argument("--step", type=positive_float, default=2e-3, help="Exudyn step = coupling step (s)")
    ap.add_argument("--repeat", type=positive_int, default=1, help="runs per case; each worker keeps its fastest")
    ap.add_argument("--workers", type=positive_int, default=1,
                    help="processes running every case at once, each pinned to its own core")
    ap.add_argument("--backends", nargs="+", choices=BACKENDS, default=list(BACKENDS), help="actuator back-ends")
    ap.add_argument("--hot-paths", nargs="+", choices=HOT_PATHS, default=list(HOT_PATHS), help="hot paths")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "exudyn_throughput.json", help="result file")
    ap.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    args = ap.parse_args(argv)
    with refusing():
        refuse_existing_output(args.json, "--json", args.force)
        refuse_step(args.step, TaskConfig().control_dt_s)
        cores = os.sched_getaffinity(0)
        if args.workers > len(cores):
            raise CliError(f"--workers {args.workers}: only {len(cores)} cores are available to this process")
        if len(set(args.backends)) != len(args.backends) or len(set(args.hot_paths)) != len(args.hot_paths):
            raise CliError("--backends and --hot-paths must not repeat a name")

    cases = [(b, c, h) for b in args.backends for c in (False, True) for h in args.hot_paths]
    first_build_errors = build_once(args.backends, args.step)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    rows = aggregate(cases, run_workers(cases, args.workers, args.seconds, args.step, args.repeat))
    elapsed = time.perf_counter() - t0
    load_after = os.getloadavg()
    for r in rows:
        lo, med = r["real_time_factor_per_core_min"], r["real_time_factor_per_core_median"]
        rtf = f"RTF/core min {lo:6.1f}x median {med:6.1f}x" if lo else "RTF/core    -"
        print(f"{r['backend']:9s} {r['hot_path']:9s} contact={r['contact']!s:5s} {rtf}"
              f"{'' if r['completed'] else '  (' + str(r['error'])[:200] + ')'}")
    ratio = fmu_to_hydraulic_wall_ratio(rows)
    print(f"fmu / hydraulic wall (compiled): {ratio}")
    out = {"cases": rows, "fmu_to_hydraulic_wall_ratio": ratio,
           "goal_real_time_factor": GOAL_REAL_TIME_FACTOR,
           "goal_fmu_to_hydraulic_wall_ratio": GOAL_FMU_TO_HYDRAULIC_WALL_RATIO,
           "workers": args.workers, "repeat": args.repeat, "seconds": args.seconds, "step_s": args.step,
           "backends": args.backends, "hot_paths": args.hot_paths, "elapsed_s": elapsed,
           "first_build_errors": first_build_errors,
           **provenance("cpu"), "load_average": {"before": load_before, "after": load_after},
           "note": "per core: one world per process, `workers` processes at once, each pinned to its own core; "
                   "scripted sinusoidal joint goals; contact = penalty contact (fidelity.exudyn.contact), log lying "
                   "under the grapple; hot_path = compiled C (fidelity/exudyn/_compiled) or the numpy/Python "
                   "reference code; each worker's best of `repeat` runs; RTF min / median over the workers"}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, out)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    cli.run_main(main)
