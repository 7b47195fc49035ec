"""Several ``policies.train`` runs side by side on one device, each evaluated on the same fresh episodes when done.

A run is a :class:`RunSpec` (a name and its ``policies.train`` arguments); its folder is ``RUNS/NAME``. Every run is
its own process (``parallel`` at a time), so one GPU trains several seeds or settings at once. Rerunning resumes
every unfinished run (``policies.train`` resumes from its folder) and keeps finished runs and their evaluations;
run folders of separate machines can be merged by copying them under one ``RUNS``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from policies.logging import metric_rows

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class RunSpec:
    """One training run of a sweep."""

    name: str
    """Run folder name under the sweep's runs folder (may contain ``/`` for a sub-folder)."""
    train_args: tuple[str, ...]
    """``policies.train`` arguments, without ``--out`` and ``--device`` (the sweep sets them)."""


def read_progress(out: Path) -> dict | None:
    """A run folder's ``progress.json``, or None when it has none (or it is unreadable)."""
    try:
        return json.loads((Path(out) / "progress.json").read_text())
    except (OSError, ValueError):
        return None


def finished(out: Path) -> bool:
    return bool((read_progress(out) or {}).get("done"))


def run_side_by_side(specs: Sequence[RunSpec], runs: Path, device: str, parallel: int,
                     time_limit_s: float = 0.0, log: Callable[[str], None] = print) -> list[str]:
    """Train every unfinished run of ``specs``, ``parallel`` processes at a time; each process's output goes to
    ``RUNS/NAME.log``. ``time_limit_s`` > 0 pauses each run at its next chunk after that long (resume later).
    Returns the names of the runs whose process failed."""
    pending = [s for s in specs if not finished(runs / s.name)]
    running: dict[str, subprocess.Popen] = {}
    failed: list[str] = []
    t0 = time.time()
    while pending or running:
        while pending and len(running) < parallel:
            spec = pending.pop(0)
            out = runs / spec.name
            out.parent.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, "-m", "policies.train", *spec.train_args, "--device", device, "--out", str(out),
                   *(["--time-limit-s", str(time_limit_s)] if time_limit_s else [])]
            with open(runs / f"{spec.name}.log", "a") as f:
                running[spec.name] = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
            log(f"{spec.name}: training")
        time.sleep(2)
        for name, proc in list(running.items()):
            if proc.poll() is None:
                continue
            del running[name]
            state = "finished" if finished(runs / name) else f"stopped (exit {proc.returncode})"
            log(f"{name}: {state} after {time.time() - t0:.0f} s")
            if proc.returncode:
                failed.append(name)
    return failed


def evaluate_best(out: Path, stage: int, episodes: int, seed: int, device: str) -> dict | None:
    """Evaluate the run's best model of curriculum ``stage`` with ``python -m policies.evaluate`` on ``episodes``
    fresh episodes (``seed``); the result file in the run folder is kept and reused. None if the run has no such
    model."""
    progress = read_progress(out) or {}
    best = progress.get("best", {}).get(str(stage))
    if best is None:
        return None
    path = Path(out) / f"eval_{Path(best['path']).stem}_{episodes}_seed{seed}.json"
    if not path.exists():
        subprocess.run([sys.executable, "-m", "policies.evaluate", "--checkpoint", str(Path(out) / best["path"]),
                        "--episodes", str(episodes), "--seed", str(seed), "--device", device, "--json", str(path)],
                       check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    result = json.loads(path.read_text())
    return {"file": path.name, "checkpoint": best["path"], "checkpoint_iteration": best["iteration"],
            **{k: result[k] for k in ("success_rate_paper", "success_rate_strict", "ci95_paper", "ci95_strict",
                                      "failure_reasons", "nan_resets", "mean_time_to_success_s")}}


def curve(out: Path) -> list[dict]:
    """Per training iteration: env steps, training wall time (collection + learning, s), both success rates of the
    training episodes that ended in it (None where none ended)."""
    points, wall = [], 0.0
    for r in metric_rows(Path(out) / "metrics.csv"):
        wall += sum(float(r.get(k) or 0.0) for k in ("Perf/collection_time", "Perf/learning_time"))

        def num(key: str) -> float | None:
            v = r.get(key)
            return None if v in (None, "") else float(v)

        points.append({"iteration": int(float(r["iteration"])), "stage": int(float(r.get("stage") or 0)),
                       "env_steps": num("env_steps"), "wall_s": round(wall, 2),
                       "paper": num("success_rate_paper"), "strict": num("success_rate_strict")})
    return points


def first_reaching(points: list[dict], key: str, target: float, window: int = 5) -> dict | None:
    """The first point at which the running mean of ``key`` over its last ``window`` values reaches ``target``."""
    vals: list[float] = []
    for p in points:
        if p[key] is not None:
            vals.append(p[key])
        if len(vals) >= window and sum(vals[-window:]) / window >= target:
            return {"iteration": p["iteration"], "env_steps": p["env_steps"], "wall_s": p["wall_s"]}
    return None
