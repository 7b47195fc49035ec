"""Why grasps fail in the hydraulic model: the same seeded episodes in Exudyn with ideal and hydraulic actuators.

(``--backends`` also takes ``mjwarp`` and ``mjwarp-slow50``: the low-fi env as trained and at half set-point speed.)

A policy that transfers badly to Exudyn-hydraulic typically loses episodes as "never grasped" (reached the log,
never lifted it). This script plays the same episodes (same seed → same initial states) with both back-ends and,
per episode, measures the grasp attempt from the trajectory:

* ``offset_at_contact_m`` — tool point minus log centre (vertical ``dz``, horizontal ``dxy``) at the first step
  with both jaws on the log: how high above the log the jaws closed;
* ``pinch_steps`` — control steps with both jaws on the log, the jaw goal ``pinch_gap_rad`` or more beyond the
  jaw angle (commanded closed, blocked) and the log not lifted ``lift_height_m`` above its start: the jaws squeeze
  the log from above instead of closing under it; ``pinched`` if that lasts ``pinch_min_steps`` or more;
* ``tracking_error_before_contact`` — max |goal − q| of the crane joints j1–j4 (rad; telescope m) over the
  ``TRACK_WINDOW`` control steps before that contact: whether the servo follows the policy on the final approach;
* ``jaw_misalignment_at_contact_deg`` — at that step, how far the jaw-tip line is from crossing the log axis at
  right angles (0° = straddling it);
* ``jaw_angle_at_pinch_rad`` (mean of j8/j9 over the pinch), ``grapple_pressure_at_pinch_pa`` (grapple piston side,
  hydraulic only) and ``boom_rod_pressure_at_pinch_pa`` (the boom pressing down).

    python benchmarks/grasp_failures.py [--episodes 64] [--seed 1] [--num-envs 16] [--workers 2]
        [--checkpoint PATH] [--json out/grasp_failures.json]

Writes the JSON (per-episode rows + a summary per back-end) and a Markdown table next to it.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
import torch

from fidelity.env import Randomization
from fidelity.exudyn.actuation import FUNCTIONS
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.lowfi.env import make_env
from fidelity.spec import ACTIVE_JOINT_NAMES
from fidelity.task import FAILURE_REASONS, TaskConfig
from infra import cli
from infra.files import atomic_write_json, atomic_write_text
from infra.host import provenance
from policies.checkpoint import CheckpointError, validate_checkpoint
from policies.evaluate import SHIPPED, load_policy

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)

JAWS = [ACTIVE_JOINT_NAMES.index(j) for j in ("j8", "j9")]  # in the 7 active joints
GRAPPLE, BOOM = FUNCTIONS.index("grapple"), FUNCTIONS.index("boom_lift")  # hydraulic function index
TRACK_WINDOW = 20  # control steps (1.8 s) before the first two-jaw contact
BACKENDS = ("ideal", "hydraulic", "mjwarp", "mjwarp-slow50")


def make_backend_env(backend: str, num_envs: int, workers: int, task, seed: int):
    """Exudyn with ``ideal``/``hydraulic`` actuators, or the low-fi mujoco-warp env (CPU) as trained
    (``mjwarp``) or with every function's set-point at half speed (``mjwarp-slow50``,
    ``Randomization.actuator_rate_scale``). The same seed gives the same initial states in all four."""
    if backend in ("ideal", "hydraulic"):
        return ExudynVecEnv(num_envs, make_sim_config(backend), workers=min(workers, num_envs),
                            task_config=task, seed=seed)
    slow = Randomization(actuator_rate_scale=(0.5, 0.5)) if backend == "mjwarp-slow50" else Randomization()
    return make_env(num_envs, device="cpu", task_config=task, seed=seed, randomization=slow)


def play(backend: str, episodes: int, seed: int, num_envs: int, workers: int, checkpoint: Path | None,
         pinch_gap_rad: float, pinch_min_steps: int) -> list[dict]:
    """Per-episode grasp measurements of ``episodes`` seeded episodes with one actuator back-end."""
    task = TaskConfig()  # the paper's r1r2+r3, w 10 (rewards are not used here)
    env = make_backend_env(backend, num_envs, workers, task, seed)
    rows: list[dict] = []
    try:
        policy = load_policy(checkpoint or SHIPPED, env)
        lift_m = task.lift_height_m
        hydraulic = backend == "hydraulic"
        with torch.inference_mode():
            while len(rows) < episodes:
                obs = env.reset()
                z0 = env.task.start_z.cpu().numpy().copy()  # the log's rest height this episode
                take = min(num_envs, episodes - len(rows))
                first_both = np.full(num_envs, -1)
                offset = np.full((num_envs, 2), np.nan)
                misalign = np.full(num_envs, np.nan)
                track = np.zeros((env.max_episode_length, num_envs))  # max |goal − q| of j1–j4 per step
                pinch = np.zeros(num_envs, dtype=int)
                jaw_sum, grapple_sum, boom_sum = np.zeros(num_envs), np.zeros(num_envs), np.zeros(num_envs)
                for k in range(env.max_episode_length):
                    obs, _, _, _ = env.step(policy(obs))
                    if k == env.max_episode_length - 1:
                        break  # the worlds were reset inside this step: the state is a new episode's
                    s = env.sim.state()
                    track[k] = (env.goal[:, :4] - s.q[:, :4]).abs().amax(dim=1).numpy()
                    both = s.jaw_contact.all(dim=1).numpy()
                    err = (s.p_gb - s.p_l).numpy()
                    new = both & (first_both < 0)
                    first_both[new] = k + 1
                    offset[new] = np.stack([err[new, 2], np.linalg.norm(err[new, :2], axis=1)], axis=1)
                    misalign[new] = jaw_misalignment_deg(s.p_gl.numpy(), s.p_gr.numpy(), s.H_l.numpy())[new]
                    jaw = s.q[:, JAWS].numpy().mean(axis=1)
                    gap = env.goal[:, JAWS].numpy().mean(axis=1) - jaw
                    lifted = s.p_l[:, 2].numpy() > z0 + lift_m
                    pinching = both & (gap >= pinch_gap_rad) & ~lifted
                    pinch += pinching
                    jaw_sum += np.where(pinching, jaw, 0.0)
                    if hydraulic:
                        p = env.sim.pressures()  # (N, 2, 6) Pa: A / B chambers
                        grapple_sum += np.where(pinching, p[:, 0, GRAPPLE], 0.0)
                        boom_sum += np.where(pinching, p[:, 1, BOOM], 0.0)
                reason = env.last_outcome["reason"].cpu().numpy()
                paper = env.last_outcome["success_paper"].cpu().numpy()
                for i in range(take):
                    n = max(int(pinch[i]), 1)
                    rows.append({
                        "episode": len(rows), "outcome": FAILURE_REASONS[int(reason[i])],
                        "success_paper": bool(paper[i]),
                        "first_two_jaw_contact_step": int(first_both[i]),
                        "offset_at_contact_m": None if first_both[i] < 0 else
                        {"dz": float(offset[i, 0]), "dxy": float(offset[i, 1])},
                        "jaw_misalignment_at_contact_deg": None if first_both[i] < 0 else float(misalign[i]),
                        "tracking_error_before_contact": None if first_both[i] < 1 else
                        float(track[max(0, first_both[i] - 1 - TRACK_WINDOW):first_both[i] - 1, i].max(initial=0.0)),
                        "pinch_steps": int(pinch[i]), "pinched": bool(pinch[i] >= pinch_min_steps),
                        "jaw_angle_at_pinch_rad": float(jaw_sum[i] / n) if pinch[i] else None,
                        "grapple_pressure_at_pinch_pa": float(grapple_sum[i] / n) if hydraulic and pinch[i] else None,
                        "boom_rod_pressure_at_pinch_pa": float(boom_sum[i] / n) if hydraulic and pinch[i] else None,
                    })
    finally:
        if hasattr(env, "close"):  # Exudyn worker processes
            env.close()
    return rows


def jaw_misalignment_deg(p_left: np.ndarray, p_right: np.ndarray, log_quat: np.ndarray) -> np.ndarray:
    """(N,) how far the jaws are from straddling the log, deg: 90° minus the angle between the jaw-tip line
    (left → right tip) and the log axis (its local x, quaternion w, x, y, z), both projected on the ground plane.
    0° = jaws close across the log, 90° = along it."""
    w, x, y, z = log_quat.T
    axis = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z)], axis=1)  # R·e_x, horizontal part
    jaw = (p_right - p_left)[:, :2]
    cos = np.abs((axis * jaw).sum(1)) / np.maximum(np.linalg.norm(axis, axis=1) * np.linalg.norm(jaw, axis=1), 1e-9)
    return np.degrees(np.arcsin(np.clip(cos, 0.0, 1.0)))


def summarize(rows: list[dict]) -> dict:
    """Outcome counts, pinch shares and the median closing height by outcome group."""
    def med(vals):
        vals = [v for v in vals if v is not None]
        return statistics.median(vals) if vals else None

    counts: dict[str, int] = {}
    for r in rows:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    ng = [r for r in rows if r["outcome"] == "never_grasped"]
    groups = {"success": [r for r in rows if r["outcome"] == "success"], "never_grasped": ng}

    def by_group(value) -> dict:  # median of value(row) among the successes and among the never-grasped
        return {g: med([value(r) for r in group]) for g, group in groups.items()}

    pinched_ng = [r for r in ng if r["pinched"]]
    return {
        "episodes": len(rows), "outcomes": counts,
        "success_rate_paper": sum(r["success_paper"] for r in rows) / max(1, len(rows)),
        "never_grasped": len(ng), "never_grasped_pinched": len(pinched_ng),
        "pinched_any_outcome": sum(r["pinched"] for r in rows),
        "median_dz_at_contact_m": by_group(lambda r: r["offset_at_contact_m"] and r["offset_at_contact_m"]["dz"]),
        "median_jaw_misalignment_at_contact_deg": by_group(lambda r: r.get("jaw_misalignment_at_contact_deg")),
        "median_tracking_error_before_contact": by_group(lambda r: r.get("tracking_error_before_contact")),
        "median_jaw_angle_at_pinch_rad": med([r["jaw_angle_at_pinch_rad"] for r in pinched_ng]),
        "median_grapple_pressure_at_pinch_pa": med([r["grapple_pressure_at_pinch_pa"] for r in pinched_ng]),
        "median_boom_rod_pressure_at_pinch_pa": med([r["boom_rod_pressure_at_pinch_pa"] for r in pinched_ng]),
    }


def table(summaries: dict[str, dict]) -> str:
    def f(v, scale=1.0, fmt=".2f"):
        return "–" if v is None else format(v * scale, fmt)

    lines = ["| back-end | episodes | success (paper) | never grasped | of which pinched | pinched (any outcome) "
             "| median dz at contact: success / never grasped (m) "
             "| jaw misalignment at contact: success / never grasped (°) "
             "| j1–j4 goal tracking before contact: success / never grasped "
             "| jaw angle at pinch (rad) "
             "| grapple / boom-rod pressure at pinch (MPa) |",
             "|---|---:|---:|---:|---:|---:|---|---|---|---:|---|"]
    for name, s in summaries.items():
        dz, mis = s["median_dz_at_contact_m"], s["median_jaw_misalignment_at_contact_deg"]
        trk = s["median_tracking_error_before_contact"]
        lines.append(f"| {name} | {s['episodes']} | {s['success_rate_paper']:.3f} | {s['never_grasped']} | "
                     f"{s['never_grasped_pinched']} | {s['pinched_any_outcome']} | {f(dz['success'])} / "
                     f"{f(dz['never_grasped'])} | {f(mis['success'], fmt='.0f')} / "
                     f"{f(mis['never_grasped'], fmt='.0f')} | "
                     f"{f(trk['success'], fmt='.3f')} / {f(trk['never_grasped'], fmt='.3f')} | "
                     f"{f(s['median_jaw_angle_at_pinch_rad'])} | "
                     f"{f(s['median_grapple_pressure_at_pinch_pa'], 1e-6, '.1f')} / "
                     f"{f(s['median_boom_rod_pressure_at_pinch_pa'], 1e-6, '.1f')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    p = cli.ArgumentParser(prog="python benchmarks/grasp_failures.py", description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=cli.positive_int, default=64, help="episodes per back-end")
    p.add_argument("--seed", type=cli.nonnegative_int, default=1, help="episode seed (the same on every back-end)")
    p.add_argument("--num-envs", type=cli.positive_int, default=16, help="worlds per batch")
    p.add_argument("--workers", type=cli.nonnegative_int, default=2, help="Exudyn worker processes")
    p.add_argument("--checkpoint", type=Path, default=None, help=f"policy; none: {SHIPPED.relative_to(ROOT)}")
    p.add_argument("--backends", nargs="+", default=["ideal", "hydraulic"], choices=BACKENDS, help="back-ends to play")
    p.add_argument("--pinch-gap-rad", type=cli.positive_float, default=0.2,
                   help="jaw goal beyond the jaw angle that counts as commanded closed (rad)")
    p.add_argument("--pinch-min-steps", type=cli.positive_int, default=20, help="20 control steps = 1.8 s")
    p.add_argument("--json", type=Path, default=ROOT / "out" / "grasp_failures.json",
                   help="result file; the Markdown table is written beside it")
    args = p.parse_args(argv)
    with cli.refusing(CheckpointError):
        if len(set(args.backends)) != len(args.backends):
            raise cli.CliError(f"--backends repeats a value: {' '.join(args.backends)}")
        cli.refuse_unwritable_file(args.json, "--json")
        if args.checkpoint is not None:
            validate_checkpoint(args.checkpoint)

    per_backend = {b: play(b, args.episodes, args.seed, args.num_envs, args.workers, args.checkpoint,
                           args.pinch_gap_rad, args.pinch_min_steps) for b in args.backends}
    summaries = {b: summarize(rows) for b, rows in per_backend.items()}
    result = {"benchmark": "grasp_failures", **provenance("cpu"), "seed": args.seed,
              "checkpoint": str(args.checkpoint or "shipped"), "pinch_gap_rad": args.pinch_gap_rad,
              "pinch_min_steps": args.pinch_min_steps, "summary": summaries, "episodes": per_backend}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.json, result)
    md = table(summaries)
    atomic_write_text(args.json.with_suffix(".md"), md + "\n")
    print(md)
    return result


if __name__ == "__main__":
    cli.run_main(main)
