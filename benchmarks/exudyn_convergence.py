"""Step-size study of the Exudyn-hydraulic forwarder: which results are physics and which are the step.

Four parts, each over the cases ``--cases`` (Exudyn/coupling step h : hydraulic sub-step, in ms; default
``2:0.25 1:0.25 0.5:0.125 2:0.0625`` — the default setting, the step halved twice, and the default step with a 4×
finer hydraulic sub-step):

1. **Oracle episodes** (``--episodes``, default 256, the same seeded initial states in every case): success (paper
   and strict criterion, Wilson 95 % intervals), cycle time (first time the paper criterion holds, successful
   episodes), pump energy per loaded log (ratio estimator, bootstrap 95 % interval over episodes) and peak chamber
   pressure per episode (sampled every control period; mean with a t-interval). Each case is compared with the
   finest (smallest h, then smallest sub-step): ``agree`` = the two 95 % intervals overlap; the paired difference
   (same seeds) and its 95 % interval are reported too.
2. **Single-function step responses**: the crane at rest, one function's valve opened to ``--step-command`` for
   0.5 s and closed; after the closing the pressure of the loaded chamber rings. Ringing frequency and damping
   ratio (least-squares fit of a damped cosine over three periods, :func:`ringing`) per function and case;
   converged = within 2 % of the finest case; and the steps the coupling's corrector solved twice.
3. **Closed-valve chatter**: valves closed at rest for 2 s; the share of Exudyn steps on which a joint velocity
   (j2, j4, j7, j8) changes sign, and the largest joint speed, per case.
4. **Scripted trajectory**: all functions moving at once through the servo layer for 1.8 s (no contact); the
   largest joint and chamber-pressure differences to the finest case.

Episodes run in chunks of ``--num-envs`` worlds (chunk c uses seed ``--seed`` + c); each chunk's result is written
to ``<out>.parts/<case>/chunk_<c>.json`` as it finishes, so an interrupted run resumes where it stopped and parts
computed on several machines merge (``--merge-parts DIR ...``). The report (JSON + Markdown) covers the chunks present:
a case with fewer than ``--episodes`` is marked incomplete and compared with the finest case on the episodes both
have. The step responses, chatter and scripted trajectory are cached beside the chunks (``--responses-only``
computes only them).

    python benchmarks/exudyn_convergence.py [--episodes 256] [--workers 2] [--cases 2:0.25 1:0.25 0.5:0.125 2:0.0625]
        [--json out/exudyn_convergence.json] [--parts-only] [--merge-parts DIR ...] [--force]
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from fidelity.crane_drives import FUNCTIONS
from fidelity.episodes import SOLVER_FAILURE, run_episodes
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.exudyn.sim import ExudynSimConfig, ExudynWorld
from fidelity.oracle import Oracle, OracleActor
from fidelity.spec import BOOM_ELEVATION_AT_ZERO_RAD, DEFAULT_SPEC, JIB_ANGLE_AT_ZERO_RAD
from fidelity.task import TaskConfig, wilson_interval
from infra import cli
from infra.cli import (
    ArgumentParser,
    fail,
    float_in,
    nonnegative_int,
    positive_int,
    refuse_existing_output,
    refuse_unwritable_dir,
    refusing,
)
from infra.files import atomic_write_json, atomic_write_text
from infra.host import machine_info, provenance

ROOT = Path(__file__).resolve().parents[1]
CHATTER_JOINTS = {"j2": 1, "j4": 3, "j7": 6, "j8": 7}
REST_Q = np.array([0.0, 0.1, 0.1, 0.5, 0.0, 0.0, 1.0, -0.3, -0.3])  # crane joints of the rest pose (rad / m)
T95 = 1.959963984540054


# ---------------------------------------------------------------------------- cases
def parse_case(text: str) -> tuple[float, float]:
    """``"h_ms:substep_ms"`` → (h_s, substep_s); the sub-step must not exceed h."""
    try:
        h_ms, sub_ms = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"case {text!r}: expected STEP_MS:SUBSTEP_MS, e.g. 2:1") from None
    if not (h_ms > 0 and sub_ms > 0 and math.isfinite(h_ms) and math.isfinite(sub_ms)):
        raise ValueError(f"case {text!r}: steps must be finite and > 0")
    if sub_ms > h_ms:
        raise ValueError(f"case {text!r}: the hydraulic sub-step is longer than the step")
    if abs(TaskConfig().control_dt_s / (h_ms * 1e-3) - round(TaskConfig().control_dt_s / (h_ms * 1e-3))) > 1e-6:
        raise ValueError(f"case {text!r}: the control period {TaskConfig().control_dt_s} s is not a multiple of h")
    return h_ms * 1e-3, sub_ms * 1e-3


def case_name(h_s: float, sub_s: float) -> str:
    return f"h{h_s * 1e3:g}ms_sub{sub_s * 1e3:g}ms"


def sim_config(h_s: float, sub_s: float, contact: bool = True) -> ExudynSimConfig:
    cfg = make_sim_config("hydraulic", contact=contact, step_s=h_s)
    return replace(cfg, actuation=replace(cfg.actuation, hydraulic_substep_s=sub_s, coupling_step_s=h_s))


# ---------------------------------------------------------------------------- 1. oracle episodes
def run_chunk(h_s: float, sub_s: float, num_envs: int, workers: int, seed: int) -> dict:
    """One batch of ``num_envs`` oracle episodes from seed ``seed``, played through
    :func:`fidelity.episodes.run_episodes`: per-episode records (``cycle_time_s``: the time to success as a whole
    number of control periods, −1 for an episode without one; ``failures``: the messages of the scored solver
    failures)."""
    task = TaskConfig()
    env = ExudynVecEnv(num_envs, sim_config(h_s, sub_s), workers=workers, task_config=task, seed=seed)
    try:
        oracle = Oracle(num_envs, env.device, env.spec, task.control_dt_s)
        dt, t0 = task.control_dt_s, time.time()
        r = run_episodes(env, OracleActor(oracle, env), num_envs, seed=seed, hydraulic=True)
        return {"seed": seed, "num_envs": num_envs, "wall_s": time.time() - t0,
                "success_paper": r.episode_success_paper, "success_strict": r.episode_success_strict,
                "solver_failure": [o == SOLVER_FAILURE for o in r.episode_outcome],
                "cycle_time_s": [-1.0 if t is None else round(t / dt) * dt for t in r.episode_time_to_success_s],
                "energy_j": r.episode_energy_j, "peak_pressure_pa": r.episode_peak_pressure_pa,
                "failures": [msg for msg, n in r.solver_failure_reasons.items() for _ in range(n)]}
    finally:
        env.close()


def _mean_interval(x: np.ndarray) -> tuple[float, float, float]:
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    half = T95 * float(x.std(ddof=1)) / math.sqrt(len(x)) if len(x) > 1 else math.inf
    return m, m - half, m + half


def _ratio_interval(num: np.ndarray, den: np.ndarray, rng: np.random.Generator, n_boot: int = 2000):
    """Σnum/Σden with a bootstrap 95 % interval over episodes (percentile)."""
    if den.sum() == 0:
        return math.nan, math.nan, math.nan
    idx = rng.integers(0, len(num), size=(n_boot, len(num)))
    d = den[idx].sum(axis=1)
    boot = num[idx].sum(axis=1)[d > 0] / d[d > 0]
    return float(num.sum() / den.sum()), float(np.quantile(boot, 0.025)), float(np.quantile(boot, 0.975))


def summarize_episodes(chunks: list[dict]) -> tuple[dict, dict]:
    """Case statistics and the per-episode arrays (for the paired comparison)."""
    ep = {k: np.concatenate([np.asarray(c[k], dtype=float) for c in chunks])
          for k in ("success_paper", "success_strict", "solver_failure", "cycle_time_s", "energy_j",
                    "peak_pressure_pa")}
    n = len(ep["success_paper"])
    paper, strict = int(ep["success_paper"].sum()), int(ep["success_strict"].sum())
    loaded = ep["success_paper"]
    ct = ep["cycle_time_s"][(loaded > 0) & (ep["cycle_time_s"] > 0)]
    rng = np.random.default_rng(0)
    e, elo, ehi = _ratio_interval(ep["energy_j"], loaded, rng)
    c, clo, chi = _mean_interval(ct)
    p, plo, phi = _mean_interval(ep["peak_pressure_pa"])
    stats = {"episodes": n, "success_rate_paper": paper / n, "ci95_paper": list(wilson_interval(paper, n)),
             "success_rate_strict": strict / n, "ci95_strict": list(wilson_interval(strict, n)),
             "solver_failures": int(ep["solver_failure"].sum()),
             "cycle_time_s": c, "ci95_cycle_time_s": [clo, chi],
             "energy_per_loaded_log_j": e, "ci95_energy_per_loaded_log_j": [elo, ehi],
             "peak_pressure_pa": p, "ci95_peak_pressure_pa": [plo, phi],
             "wall_s": float(sum(ch["wall_s"] for ch in chunks))}
    return stats, ep


def paired_difference(a: dict, b: dict, rng: np.random.Generator) -> dict:
    """a − b per metric over the same seeded episodes, with bootstrap 95 % intervals."""
    n = len(a["success_paper"])
    idx = rng.integers(0, n, size=(2000, n))
    out = {}

    def boot(fn):
        vals = np.array([fn(i) for i in idx])
        vals = vals[np.isfinite(vals)]
        return [float(np.quantile(vals, 0.025)), float(np.quantile(vals, 0.975))] if len(vals) else [math.nan] * 2

    for key in ("success_paper", "success_strict"):
        out[key] = {"difference": float(a[key].mean() - b[key].mean()),
                    "ci95": boot(lambda i, k=key: a[k][i].mean() - b[k][i].mean())}

    def energy(i, x):
        return x["energy_j"][i].sum() / max(x["success_paper"][i].sum(), 1)

    out["energy_per_loaded_log_j"] = {"difference": float(energy(np.arange(n), a) - energy(np.arange(n), b)),
                                      "ci95": boot(lambda i: energy(i, a) - energy(i, b))}
    both = (a["success_paper"] > 0) & (b["success_paper"] > 0)

    def cycle(i):
        m = both[i]
        return (a["cycle_time_s"][i][m] - b["cycle_time_s"][i][m]).mean() if m.any() else math.nan

    out["cycle_time_s"] = {"difference": float(cycle(np.arange(n))), "ci95": boot(cycle),
                           "episodes_both_successful": int(both.sum())}
    out["peak_pressure_pa"] = {"difference": float((a["peak_pressure_pa"] - b["peak_pressure_pa"]).mean()),
                               "ci95": boot(lambda i: (a["peak_pressure_pa"][i] - b["peak_pressure_pa"][i]).mean())}
    return out


def _overlap(a: list[float], b: list[float]) -> bool:
    return bool(a[0] <= b[1] and b[0] <= a[1])


# ---------------------------------------------------------------------------- 2. step responses
def _rest_world(h_s: float, sub_s: float) -> ExudynWorld:
    spec = DEFAULT_SPEC
    w = ExudynWorld(spec, sim_config(h_s, sub_s, contact=False))
    q = REST_Q.copy()
    q[4] = -(BOOM_ELEVATION_AT_ZERO_RAD + JIB_ANGLE_AT_ZERO_RAD + q[1] + q[2])  # grapple hanging
    w.reset(q, np.array([4.0, 0.0, spec.log.radius_m + 0.005, 1.0, 0.0, 0.0, 0.0]))
    return w


def ringing(t: np.ndarray, p: np.ndarray) -> dict:
    """Damped frequency (Hz) and damping ratio of the decaying oscillation p(t) about its final value (mean of the
    last 20 %): least-squares fit of c + A·exp(−ζωt)·cos(ω√(1−ζ²)t + φ) over three periods from the first
    maximum, started from the first two maxima above 5 % of the first (period and logarithmic decrement)."""
    x = p - p[int(0.8 * len(p)):].mean()
    i = np.arange(1, len(x) - 1)
    peaks = i[(x[i] > x[i - 1]) & (x[i] >= x[i + 1]) & (x[i] > 0)]
    if len(peaks) < 2:
        return {"frequency_hz": None, "damping_ratio": None}
    peaks = peaks[x[peaks] > 0.05 * x[peaks[0]]]
    if len(peaks) < 2:
        return {"frequency_hz": None, "damping_ratio": None}
    t0, t1 = t[peaks[0]], t[peaks[1]]
    f0 = 1.0 / (t1 - t0)
    d0 = math.log(x[peaks[0]] / x[peaks[1]])
    z0 = d0 / math.sqrt(4 * math.pi ** 2 + d0 ** 2)
    win = (t >= t0) & (t <= t0 + 3.0 / f0)
    tw, xw = t[win] - t0, x[win]

    def model(tt, a, zeta, f, phi, c):
        w = 2 * math.pi * f / math.sqrt(max(1 - zeta ** 2, 1e-9))
        return c + a * np.exp(-zeta * w * tt) * np.cos(2 * math.pi * f * tt + phi)

    try:
        (a, zeta, f, phi, c), _ = curve_fit(model, tw, xw, p0=(x[peaks[0]], z0, f0, 0.0, 0.0), maxfev=20000)
    except RuntimeError:
        return {"frequency_hz": None, "damping_ratio": None}
    rms = float(np.sqrt(np.mean((model(tw, a, zeta, f, phi, c) - xw) ** 2)))
    return {"frequency_hz": float(f), "damping_ratio": float(zeta), "amplitude_pa": float(a),
            "fit_rms_pa": rms}


def step_response(h_s: float, sub_s: float, function: int, command: float, open_s: float = 0.5,
                  after_s: float = 1.5) -> dict:
    """Open one valve for ``open_s`` at ``command``, close it, and fit the ringing of the loaded chamber."""
    w = _rest_world(h_s, sub_s)
    u = np.zeros(6)
    ts, pa, pb = [], [], []
    n_open, n_after = int(round(open_s / h_s)), int(round(after_s / h_s))
    for k in range(n_open + n_after):
        u[function] = command if k < n_open else 0.0
        w.act.valve_override = u.copy()
        if not w.model.advance(h_s):
            return {"error": w.model.solver_error}
        last = w.act.last
        ts.append((k + 1) * h_s)
        pa.append(last.pressure_a_pa[function])
        pb.append(last.pressure_b_pa[function])
    t, pa, pb = np.array(ts), np.array(pa), np.array(pb)
    after = t > open_s + 1e-9
    chamber = "A" if pa[after].std() >= pb[after].std() else "B"
    p = pa if chamber == "A" else pb
    fit = ringing(t[after] - open_s, p[after])
    return {"function": FUNCTIONS[function], "chamber": chamber, "final_pressure_pa": float(p[-1]),
            "peak_after_close_pa": float(p[after].max()), "steps": len(t), "corrected_steps": w.corrected_steps,
            **fit}


# ---------------------------------------------------------------------------- 3. chatter
def chatter(h_s: float, sub_s: float, seconds: float = 2.0, settle_s: float = 0.5) -> dict:
    """Share of steps with a joint-velocity sign change (valves closed, at rest) and the largest joint speed."""
    w = _rest_world(h_s, sub_s)
    w.act.valve_override = np.zeros(6)
    vel = []
    for _ in range(int(round(seconds / h_s))):
        if not w.model.advance(h_s):
            return {"error": w.model.solver_error}
        vel.append(w.model.crane_qd().copy())
    v = np.array(vel)[int(round(settle_s / h_s)):]
    out = {}
    for name, j in CHATTER_JOINTS.items():
        s = np.sign(v[:, j])
        out[name] = {"sign_change_share": float(((s[1:] != s[:-1]) & (s[1:] != 0)).mean()),
                     "max_speed": float(np.abs(v[:, j]).max())}
    return out


# ---------------------------------------------------------------------------- 4. scripted trajectory
def scripted_trajectory(h_s: float, sub_s: float, control_steps: int = 20) -> dict:
    """All functions moving at once (sinusoidal joint goals through the servo layer, jaws closing, no contact) for
    ``control_steps`` control periods: joint values (9) and chamber pressures (12) at every control period."""
    w = _rest_world(h_s, sub_s)
    q0 = w.model.crane_q()[[0, 1, 2, 3, 6, 7, 8]]
    amp = np.array([0.3, 0.15, 0.15, 0.3, 0.5, 0.3, 0.3])
    q, p = [], []
    for k in range(control_steps):
        goal = q0 + amp * np.sin(2 * np.pi * 0.3 * k * w.control_dt_s)
        goal[5:] = -0.3 + 0.6 * k / control_steps
        w.set_goal(goal)
        if not w.step():
            return {"error": w.error}
        q.append(w.model.crane_q().tolist())
        p.append(w.pressures().reshape(-1).tolist())
    return {"q": q, "pressure_pa": p}


# ---------------------------------------------------------------------------- report
def report(cases: list[tuple[float, float]], parts: list[Path], n_chunks: int, num_envs: int, step_rows: dict,
           chatter_rows: dict, meta: dict, scripted: dict | None = None) -> dict | None:
    """The report over the episode chunks found in ``parts`` (a case with fewer than ``n_chunks`` is marked
    incomplete; paired differences use the chunks both cases have); None if a case has no chunk at all."""
    names = [case_name(*c) for c in cases]
    found_chunks: dict[str, list[int]] = {}
    per_case = {}
    for name in names:
        chunks, have = [], []
        for c in range(n_chunks):
            found = [p / name / f"chunk_{c:03d}.json" for p in parts if (p / name / f"chunk_{c:03d}.json").exists()]
            if found:
                chunks.append(json.loads(found[0].read_text()))
                have.append(c)
        if not chunks:
            return None
        found_chunks[name] = have
        per_case[name] = summarize_episodes(chunks)
    finest = min(cases, key=lambda c: (c[0], c[1]))
    ref = case_name(*finest)
    rng = np.random.default_rng(1)
    rows = {}
    for (h, sub), name in zip(cases, names):
        stats, ep = per_case[name]
        common = sorted(set(found_chunks[name]) & set(found_chunks[ref]))
        agree = {}
        if name != ref:
            rstats = per_case[ref][0]
            for m, ci in (("success_rate_paper", "ci95_paper"), ("success_rate_strict", "ci95_strict"),
                          ("cycle_time_s", "ci95_cycle_time_s"),
                          ("energy_per_loaded_log_j", "ci95_energy_per_loaded_log_j"),
                          ("peak_pressure_pa", "ci95_peak_pressure_pa")):
                agree[m] = _overlap(stats[ci], rstats[ci])
        steps = step_rows.get(name, {})
        conv = {}
        if name != ref:
            for fn, r in steps.items():
                rr = step_rows.get(ref, {}).get(fn, {})
                if r.get("frequency_hz") and rr.get("frequency_hz"):
                    df = abs(r["frequency_hz"] / rr["frequency_hz"] - 1)
                    dz = abs(r["damping_ratio"] / rr["damping_ratio"] - 1)
                    conv[fn] = {"frequency_rel_diff": df, "damping_rel_diff": dz,
                                "converged_2pct": bool(df <= 0.02 and dz <= 0.02)}
        traj = None
        if scripted and name != ref and "q" in scripted.get(name, {}) and "q" in scripted.get(ref, {}):
            a, b = scripted[name], scripted[ref]
            traj = {"max_joint_difference": float(np.abs(np.subtract(a["q"], b["q"])).max()),
                    "max_pressure_difference_pa": float(np.abs(np.subtract(a["pressure_pa"],
                                                                           b["pressure_pa"])).max())}
        paired = None
        if name != ref and common:
            def pick(arrays: dict, have: list[int]) -> dict:
                idx = np.concatenate([np.arange(c * num_envs, (c + 1) * num_envs)
                                      for c in (have.index(k) for k in common)])
                return {k: v[idx] for k, v in arrays.items()}
            paired = paired_difference(pick(ep, found_chunks[name]), pick(per_case[ref][1], found_chunks[ref]), rng)
            paired["episodes"] = len(common) * num_envs
        rows[name] = {"step_s": h, "hydraulic_substep_s": sub, **stats, "scripted_trajectory_vs_finest": traj,
                      "complete": len(found_chunks[name]) == n_chunks, "chunks": found_chunks[name],
                      "paired_difference_to_finest": paired,
                      "agrees_with_finest_95": agree or None, "step_responses": steps,
                      "step_responses_vs_finest": conv or None, "chatter": chatter_rows.get(name)}
    return {**meta, "finest_case": ref, "cases": rows}


def markdown(res: dict) -> str:
    lines = ["# Exudyn step-size study", "",
             f"`{res['command']}` — {res['machine'].get('cpu', '')} ({res['episodes']} oracle episodes per case, "
             f"seeds from {res['seed']}); finest case `{res['finest_case']}`.", "",
             "| case | success paper [95 %] | strict [95 %] | cycle time s [95 %] | energy/log kJ [95 %] | "
             "peak pressure MPa [95 %] | agrees with finest |", "|---|---|---|---|---|---|---|"]
    for name, r in res["cases"].items():
        ag = r["agrees_with_finest_95"]
        name = name if r["complete"] else f"{name} ({r['episodes']} episodes)"
        agree = "—" if ag is None else ("all" if all(ag.values()) else
                                        "not: " + ", ".join(k for k, v in ag.items() if not v))
        lines.append(
            f"| {name} | {r['success_rate_paper']:.3f} [{r['ci95_paper'][0]:.3f}, {r['ci95_paper'][1]:.3f}] | "
            f"{r['success_rate_strict']:.3f} [{r['ci95_strict'][0]:.3f}, {r['ci95_strict'][1]:.3f}] | "
            f"{r['cycle_time_s']:.2f} [{r['ci95_cycle_time_s'][0]:.2f}, {r['ci95_cycle_time_s'][1]:.2f}] | "
            f"{r['energy_per_loaded_log_j'] / 1e3:.0f} [{r['ci95_energy_per_loaded_log_j'][0] / 1e3:.0f}, "
            f"{r['ci95_energy_per_loaded_log_j'][1] / 1e3:.0f}] | {r['peak_pressure_pa'] / 1e6:.2f} "
            f"[{r['ci95_peak_pressure_pa'][0] / 1e6:.2f}, {r['ci95_peak_pressure_pa'][1] / 1e6:.2f}] | {agree} |")
    def step_cell(r: dict, fn: str) -> str:
        s = (r["step_responses"] or {}).get(fn, {})
        c = (r["step_responses_vs_finest"] or {}).get(fn)
        txt = "—" if not s.get("frequency_hz") else f"{s['frequency_hz']:.2f} / {s['damping_ratio']:.3f}"
        if c:
            txt += f" ({100 * c['frequency_rel_diff']:.1f} %, {100 * c['damping_rel_diff']:.1f} %)"
        return txt

    def corrected_cell(r: dict, fn: str) -> str:
        s = (r["step_responses"] or {}).get(fn, {})
        return f"{s['corrected_steps']} ({100 * s['corrected_steps'] / s['steps']:.1f} %)" if s.get("steps") else "—"

    for title, cell in (("Step responses after the valve closes (loaded chamber): ringing frequency Hz / damping "
                         "ratio.", step_cell),
                        ("Steps the coupling's corrector solved twice, per step response (share of its 2 s).",
                         corrected_cell)):
        lines += ["", title, "", "| case | " + " | ".join(FUNCTIONS) + " |", "|---|" + "---|" * len(FUNCTIONS)]
        for name, r in res["cases"].items():
            lines.append(f"| {name} | " + " | ".join(cell(r, fn) for fn in FUNCTIONS) + " |")
    lines += ["", "Scripted all-function trajectory (1.8 s, no contact) against the finest case: largest joint "
              "difference (rad or m) and largest chamber-pressure difference.", "", "| case | joints | pressure MPa |",
              "|---|---|---|"]
    for name, r in res["cases"].items():
        tr = r.get("scripted_trajectory_vs_finest")
        lines.append(f"| {name} | " + ("— | — |" if not tr else
                                       f"{tr['max_joint_difference']:.1e} | "
                                       f"{tr['max_pressure_difference_pa'] / 1e6:.3f} |"))
    lines += ["", "Closed-valve chatter: share of steps with a joint-velocity sign change (largest speed).", "",
              "| case | " + " | ".join(CHATTER_JOINTS) + " |", "|---|" + "---|" * len(CHATTER_JOINTS)]
    for name, r in res["cases"].items():
        ch = r["chatter"] or {}
        lines.append(f"| {name} | " + " | ".join(
            f"{100 * ch[j]['sign_change_share']:.1f} % ({ch[j]['max_speed']:.1e})" if j in ch else "—"
            for j in CHATTER_JOINTS) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = ArgumentParser(prog="python benchmarks/exudyn_convergence.py", description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=["2:0.25", "1:0.25", "0.5:0.125", "2:0.0625"],
                   help="STEP_MS:SUBSTEP_MS per case")
    p.add_argument("--episodes", type=positive_int, default=256, help="oracle episodes per case")
    p.add_argument("--num-envs", type=positive_int, default=32, help="worlds per chunk")
    p.add_argument("--workers", type=positive_int, default=2, help="Exudyn worker processes")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--step-command", type=float_in(-1.0, 1.0), default=0.6,
                   help="valve command of the step responses, in [-1, 1], non-zero")
    p.add_argument("--json", type=Path, default=None, help="report; default out/exudyn_convergence.json")
    p.add_argument("--parts-only", action="store_true", help="compute the episode chunks only (no report)")
    p.add_argument("--report-only", action="store_true",
                   help="write the report from the chunks present, computing no further episodes")
    p.add_argument("--responses-only", action="store_true",
                   help="compute (and cache beside the chunks) the step responses, chatter and scripted trajectory "
                   "only")
    p.add_argument("--merge-parts", type=Path, nargs="*", default=[],
                   help="further parts folders (other machines) to merge")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    args = p.parse_args(argv)
    with refusing(ValueError):
        cases = [parse_case(c) for c in args.cases]
        if len({case_name(*c) for c in cases}) != len(cases):
            raise ValueError("a case is given twice")
        if args.episodes % args.num_envs:
            raise ValueError(f"--episodes {args.episodes} is not a multiple of --num-envs {args.num_envs}")
        if args.step_command == 0:
            raise ValueError("--step-command must be in [-1, 1] and non-zero")
        modes = [f for f, on in (("--parts-only", args.parts_only), ("--report-only", args.report_only),
                                 ("--responses-only", args.responses_only)) if on]
        if len(modes) > 1:
            raise ValueError(f"{' and '.join(modes)} exclude each other: pass one of them")
        out = args.json or ROOT / "out" / "exudyn_convergence.json"
        refuse_existing_output(out, "--json", args.force or args.parts_only or args.responses_only)
        refuse_unwritable_dir(out.with_suffix(".parts"), "--json (its .parts folder)")
        for d in args.merge_parts:
            if not d.is_dir():
                raise ValueError(f"--merge-parts {d}: not a folder")
    parts_dir = out.with_suffix(".parts")
    n_chunks = args.episodes // args.num_envs
    meta = {"command": "python benchmarks/exudyn_convergence.py " + " ".join(argv if argv is not None else
                                                                             sys.argv[1:]),
            "episodes": args.episodes, "num_envs": args.num_envs, "seed": args.seed,
            "step_command": args.step_command, **provenance("cpu"), "cpu_count": os.cpu_count()}
    for h, sub in cases if not (args.responses_only or args.report_only) else ():
        name = case_name(h, sub)
        for c in range(n_chunks):
            f = parts_dir / name / f"chunk_{c:03d}.json"
            if f.exists() or any((d / name / f.name).exists() for d in args.merge_parts):
                continue
            res = run_chunk(h, sub, args.num_envs, args.workers, args.seed + c)
            res["machine"] = machine_info("cpu")
            f.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(f, res)
            ok = sum(res["success_paper"])
            print(f"{name} chunk {c + 1}/{n_chunks}: paper {ok}/{args.num_envs}, {res['wall_s']:.0f} s",
                  file=sys.stderr, flush=True)
    if args.parts_only:
        return
    step_rows, chatter_rows, scripted = {}, {}, {}
    for h, sub in cases:
        name = case_name(h, sub)
        cache = parts_dir / name / f"responses_command{args.step_command:g}.json"
        if cache.exists():
            got = json.loads(cache.read_text())
        else:
            got = {"step_responses": {FUNCTIONS[k]: step_response(h, sub, k, args.step_command) for k in range(6)},
                   "chatter": chatter(h, sub), "scripted": scripted_trajectory(h, sub), **provenance("cpu")}
            cache.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(cache, got)
        step_rows[name], chatter_rows[name], scripted[name] = got["step_responses"], got["chatter"], got["scripted"]
        print(f"{name}: step responses, chatter and scripted trajectory done", file=sys.stderr, flush=True)
    if args.responses_only:
        return
    res = report(cases, [parts_dir, *args.merge_parts], n_chunks, args.num_envs, step_rows, chatter_rows, meta,
                 scripted)
    if res is None:
        fail("a case has no episode chunk yet: run again (it resumes) or pass the other machines' --merge-parts")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, res)
    atomic_write_text(out.with_suffix(".md"), markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    cli.run_main(main)
