"""Report of a fine-tuning run: ``report.json``, ``report.md``, plots and before/after videos."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fidelity.files import atomic_write_json, atomic_write_text
from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import build_model
from fidelity.lowfi.render import render_qpos, write_video
from fidelity.machine import machine_info
from hydraulics.forwarder import FORWARDER_SUPPLY
from policies.evaluate import load_policy
from transfer.config import ppo_config
from transfer.evaluation import FUNCTIONS, path_rmse, run_episodes

METRIC_ROWS = (("success_rate_paper", "success (paper)"), ("ci95_paper", "95 % CI (paper)"),
               ("success_rate_strict", "success (strict)"), ("ci95_strict", "95 % CI (strict)"),
               ("episodes", "episodes"), ("mean_cycle_time_s", "mean cycle time (s)"),
               ("peak_pressure_max_pa", "peak chamber pressure (MPa)"),
               ("hydraulic_energy_per_loaded_log_j", "hydraulic energy per loaded log (kJ)"),
               ("solver_failures", "solver failures"), ("real_time_factor", "real-time factor"))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fmt(key: str, v) -> str:
    if v is None:  # an energy is None where an FMU function reports none
        return "not available" if key.endswith("_j") else "–"
    if isinstance(v, (list, tuple)):
        return f"{v[0]:.2f}–{v[1]:.2f}"
    if key == "peak_pressure_max_pa":
        return f"{v / 1e6:.1f}"
    if key.endswith("_j"):
        return f"{v / 1e3:.1f}"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def success_curve(out: Path, before: dict, after: dict, iterations: int, per_it: int, dagger: bool = False,
                  deployed_at: int | None = None) -> Path:
    """Training success per iteration (PPO: rsl-rl's episodes of iteration i are plotted at i + 1; DAgger: round k
    measures the policy after k refits, plotted at k) and the seeded evaluation before (0) and after
    (``deployed_at``: the deployed checkpoint's iteration/round; default the last)."""
    rows = []
    if (out / "metrics.csv").exists():
        with open(out / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    key = next((k for k in (rows[0] if rows else {}) if k.endswith("success_rate_paper")), None)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    if key:
        pts = [(float(r["iteration"]) + (0 if dagger else 1), float(r[key])) for r in rows
               if r.get(key) not in (None, "")]
        if pts:
            ax.plot(*zip(*pts), ".-", label="learner-driven episodes of round k (mean action of the "
                    "policy after k refits)" if dagger else "training episodes (stochastic policy)")
    ax.plot([0, iterations if deployed_at is None else deployed_at],
            [before["success_rate_paper"], after["success_rate_paper"]], "o--", color="k",
            label="evaluation (deterministic, seeded)")
    ax.axhline(0.94, color="r", lw=0.8, ls=":", label="94 % goal")
    ax.set_xlabel(f"DAgger round ({per_it} Exudyn env steps each)" if dagger
                  else f"fine-tuning iteration ({per_it} Exudyn env steps each)")
    ax.set_ylabel("success rate (paper criterion)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "success_vs_iteration.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


FUNCTION_TITLES = {"slew": "slew (motor)", "boom_lift": "boom lift", "jib_tilt": "jib tilt", "telescope": "telescope",
                   "rotator": "rotator (motor)", "grapple": "grapple"}


def pressure_plot(out: Path, relief_pressure_pa: float = FORWARDER_SUPPLY.relief_pressure_pa) -> Path | None:
    """Chamber pressures of episode 1 before and after fine-tuning: one panel per crane function (chamber/port A
    solid, B dashed; before grey, after coloured) with the relief setting drawn as a line (MPa)."""
    traces = {n: np.load(out / f"traces_{n}.npz") for n in ("before", "after")}
    if all(t["pressures"].size == 0 for t in traces.values()):
        return None
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True, sharey=True)
    styles = {"before": {"A": dict(color="0.55", lw=0.9), "B": dict(color="0.55", lw=0.9, ls="--")},
              "after": {"A": dict(color="tab:blue", lw=1.0), "B": dict(color="tab:orange", lw=1.0, ls="--")}}
    for j, (ax, fn) in enumerate(zip(axes.flat, FUNCTIONS)):
        for name, t in traces.items():
            p = t["pressures"]
            if not p.size:
                continue
            time_s = np.arange(1, len(p) + 1) * float(t["dt"])
            for c, chamber in enumerate("AB"):
                ax.plot(time_s, p[:, c, j] / 1e6, label=f"{chamber}, {name}", **styles[name][chamber])
        ax.axhline(relief_pressure_pa / 1e6, color="r", lw=0.8, ls=":",
                   label=f"relief setting ({relief_pressure_pa / 1e6:.0f} MPa)")
        ax.set_title(FUNCTION_TITLES.get(fn, fn), fontsize=9)
        ax.grid(alpha=0.3)
        if j % 2 == 0:
            ax.set_ylabel("pressure (MPa)")
    for ax in axes[-1]:
        ax.set_xlabel("simulated time (s)")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle("chamber pressures, episode 1 (same initial state): before and after fine-tuning", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    path = out / "pressure_traces.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def lowfi_path(args, task, checkpoint: Path, n: int) -> np.ndarray:
    """Grapple path (n, T, 3) of the low-fi env on the same seeded initial states (first batch)."""
    env = make_env(n, device="cpu", backend=args.lowfi_backend, task_config=task, seed=args.seed)
    _, traces = run_episodes(env, load_policy(checkpoint, env), n, hydraulic=False)
    return traces["p_gb"]


def path_plot(out: Path, low: np.ndarray | None) -> tuple[Path, dict]:
    traces = {n: np.load(out / f"traces_{n}.npz")["p_gb"] for n in ("before", "after")}
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name, p in (("low-fi (low-fi policy)", low), ("Exudyn before", traces["before"]),
                    ("Exudyn after", traces["after"])):
        if p is None:
            continue
        ax[0].plot(p[0, :, 0], p[0, :, 1], label=name)
        ax[1].plot(np.arange(p.shape[1]) * 0.09, p[0, :, 2], label=name)
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("grapple height z (m)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("grapple tool-centre path, episode 1 (same seeded initial state)", fontsize=9)
    fig.tight_layout()
    path = out / "grapple_path.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    rmse = {n: (path_rmse(p, low) if low is not None else None) for n, p in traces.items()}
    return path, rmse


VIDEO_SIZE_PX = (640, 360)


def videos(out: Path, fidelity: str, method: str) -> dict:
    """``video_before.mp4`` / ``video_after.mp4``: episode 1 of each evaluation, rendered with the camera following
    the grapple, labelled with the fidelity, the phase and the simulated time."""
    result = {}
    model = build_model()
    phases = {"before": "zero-shot (before fine-tuning)", "after": f"after {method} fine-tuning"}
    for name, phase in phases.items():
        t = np.load(out / f"traces_{name}.npz")
        if t["qpos"].size == 0:
            result[name] = {"path": None, "error": "no qpos recorded"}
            continue
        try:
            dt_s = float(t["dt"])
            frames = render_qpos(model, t["qpos"], *VIDEO_SIZE_PX, label=f"{fidelity}, {phase}", dt_s=dt_s)
            path = out / f"video_{name}.mp4"
            write_video(frames, path, 1.0 / dt_s)
            result[name] = {"path": path.name, "error": None}
        except Exception as exc:  # noqa: BLE001 - headless GL missing: say so in the report, keep the run
            result[name] = {"path": None, "error": str(exc).splitlines()[0][:300]}
    return result


def lowfi_env_steps(meta: dict) -> int | None:
    """Low-fidelity env steps that produced a checkpoint, from its metadata (None when it does not say)."""
    if meta.get("num_envs") and meta.get("iteration"):
        steps = int(meta["num_envs"]) * int(meta.get("ppo", {}).get("num_steps_per_env", 32)) \
            * int(meta["iteration"]) * int(meta.get("world_size", 1))
        # a warm-started policy's budget includes the imitation rollouts
        return steps + int(meta.get("provenance", {}).get("warm_start_env_steps", 0))
    if meta.get("env_steps"):  # an imitation clone (policies.pretrain) records its demonstration steps
        return int(meta["env_steps"])
    return None


def write_report(args, task, meta: dict, checkpoint: Path, progress: dict) -> dict:
    out: Path = args.out
    before, after = progress["before"], progress["after"]
    ppo = ppo_config(meta, args)
    dagger = getattr(args, "method", "ppo") == "dagger"
    # env steps per plotted point: a DAgger round of --dagger-episodes episodes, or a PPO iteration
    per_it = args.dagger_episodes * task.episode_steps if dagger else ppo.num_steps_per_env * args.num_envs
    ft_steps = int(progress.get("env_steps", 0))  # both fine-tuning phases keep the running total there
    lowfi_steps = lowfi_env_steps(meta)
    best_at = (progress.get("best") or {}).get("iteration")
    if best_at is not None and progress.get("finetuned_from_file") == "last.pt":
        best_at = None
    plots = {"success_vs_iteration": success_curve(out, before, after, progress["iterations_done"], per_it,
                                                   dagger, best_at).name}
    pp = pressure_plot(out)
    plots["pressure_traces"] = pp.name if pp else None
    n = min(args.episodes, args.num_envs)
    try:
        low = lowfi_path(args, task, checkpoint, n)
        low_err = None
    except Exception as exc:  # noqa: BLE001
        low, low_err = None, str(exc)[:300]
    gp, rmse = path_plot(out, low)
    plots["grapple_path"] = gp.name
    fidelity_label = {"ideal": "Exudyn, ideal actuators", "hydraulic": "Exudyn, hydraulic actuators",
                      "fmu": "Exudyn, FMU actuators"}[args.actuators]
    vids = videos(out, fidelity_label, "DAgger" if dagger else "PPO") if not args.no_video else {"before": {"path": None, "error": "--no-video"},
                                                    "after": {"path": None, "error": "--no-video"}}
    report = {
        "checkpoint": str(checkpoint), "finetuned_checkpoint": "finetuned.pt",
        "fidelity": f"exudyn-{args.actuators}", "fmu": str(args.fmu) if args.fmu else None,
        "config": progress["config"], "task": {"reward": task.reward, "stage": task.stage,
                                                "episode_steps": task.episode_steps},
        "before": before, "after": after,
        "finetune": {"method": "dagger" if dagger else "ppo",
                     "iterations": progress["iterations_done"], "num_envs": args.num_envs, "workers": args.workers,
                     "env_steps": ft_steps, "lowfi_env_steps": lowfi_steps,
                     "fraction_of_lowfi_budget": ft_steps / lowfi_steps if lowfi_steps else None,
                     **({"rounds": progress.get("dagger_rounds", []), "anchor": progress.get("anchor"),
                         "anchor_lowfi_env_steps": (progress.get("anchor") or {}).get("env_steps"),
                         "dagger_lr": args.dagger_lr, "dagger_epochs": args.dagger_epochs, "beta0": args.beta0,
                         "dagger_episodes": args.dagger_episodes, "dagger_repeat": args.dagger_repeat} if dagger else
                        {"learning_rate": ppo.learning_rate, "num_steps_per_env": ppo.num_steps_per_env,
                         "critic_warmup_iterations": getattr(args, "critic_warmup", 0)}),
                     "selected": {"file": progress.get("finetuned_from_file", "last.pt"), **(progress.get("best") or {})}},
        "goal_reached": after["success_rate_paper"] >= 0.94,
        "grapple_path_rmse_vs_lowfi_m": rmse, "lowfi_path_error": low_err,
        "plots": plots, "videos": vids, "wall_time_s": progress["wall_time_s"], "machine": machine_info("cpu"),
    }
    atomic_write_json(out / "report.json", report)
    if dagger:
        a_steps = report["finetune"]["anchor_lowfi_env_steps"]
        how = (f"{progress['iterations_done']} DAgger rounds (the last one only measures) × {args.dagger_episodes} "
               f"episodes, oracle-labelled, refit on them plus {args.anchor_episodes} low-fi oracle demonstrations "
               f"({a_steps} low-fi steps)")
        chosen = (f" Deployed: the policy measured in round {progress['best']['iteration']} (highest learner "
                  f"success, paper + strict {progress['best']['score']:.3f})." if progress.get("best") else "")
    else:
        how = f"{progress['iterations_done']} PPO iterations × {args.num_envs} envs × {ppo.num_steps_per_env} steps"
        chosen = (f" Deployed: the chunk ending at iteration {progress['best']['iteration']} (highest training "
                  f"success, {progress['best']['score']:.3f})." if progress.get("best") else "")
    lines = [f"# Sim-to-sim transfer: {report['fidelity']}", "",
             f"Policy `{checkpoint}` → fine-tuned `finetuned.pt` ({ft_steps} Exudyn env steps, {how}"
             + (f"; {100 * ft_steps / lowfi_steps:.2f} % of the low-fi budget of {lowfi_steps}" if lowfi_steps else "")
             + ")." + chosen, "",
             f"Episodes: {before['episodes']} seeded (seed {args.seed}), {task.episode_steps} steps each. "
             f"Goal ≥ 94 % (paper criterion) after fine-tuning: **{'reached' if report['goal_reached'] else 'not reached'}**.",
             "", "| metric | before (zero-shot) | after fine-tuning |", "|---|---|---|"]
    for key, label in METRIC_ROWS:
        lines.append(f"| {label} | {_fmt(key, before.get(key))} | {_fmt(key, after.get(key))} |")
    fr = lambda d: ", ".join(f"{k} {v}" for k, v in d["failure_reasons"].items() if v)  # noqa: E731
    lines += [f"| outcomes | {fr(before)} | {fr(after)} |",
              f"| grapple-path RMSE vs low-fi (m) | {_fmt('', rmse['before'])} | {_fmt('', rmse['after'])} |", "",
              "Plots: " + ", ".join(f"`{v}`" for v in plots.values() if v) + ".", "",
              "Videos: " + "; ".join(f"{k}: `{v['path']}`" if v["path"] else f"{k}: not written ({v['error']})"
                                     for k, v in vids.items()) + ".", "",
              "Hydraulic energy: pump energy integrated over every coupling step of the evaluation episodes, per "
              "loaded log (paper criterion).", "",
              "Wall time (s): " + ", ".join(f"{k} {v:.0f}" for k, v in progress["wall_time_s"].items()) + "."]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    return report
