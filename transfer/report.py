"""Report of a fine-tuning run: ``report.json``, ``report.md``, plots and before/after videos.

``report.md`` is rendered from ``report.json`` alone (:func:`markdown`), so a finished run's report can be rebuilt
from its folder: ``python -m transfer.report DIR`` rewrites ``DIR/report.md``, ``DIR/report.json`` (paths relative
to the repository or to ``DIR``; no oracle rate for a round without oracle-driven episodes) and, from
``DIR/metrics.csv``, ``DIR/success_vs_iteration.png``.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np

from fidelity.crane_drives import crane_supply
from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import build_model
from fidelity.lowfi.render import render_qpos, write_video
from fidelity.machine import load_machine
from fidelity.spec import DEFAULT_SPEC
from infra import cli
from infra.files import atomic_write_json, atomic_write_text
from infra.host import provenance
from policies.evaluate import load_policy
from transfer.config import ppo_config
from transfer.evaluation import FUNCTIONS, path_rmse, run_episodes
from transfer.progress import StepProgress
from transfer.progress import bar as progress_bar

ROOT = Path(__file__).resolve().parents[1]
GOAL = 0.94  # paper criterion, the paper's best agent (Kurinov et al.)

METRIC_ROWS = (("success_rate_paper", "success (paper)"), ("ci95_paper", "95 % CI (paper)"),
               ("success_rate_strict", "success (strict)"), ("ci95_strict", "95 % CI (strict)"),
               ("episodes", "episodes"), ("mean_time_to_success_s", "mean time to success (s)"),
               ("peak_pressure_max_pa", "peak chamber pressure (MPa)"),
               ("hydraulic_energy_per_loaded_log_j", "hydraulic energy per loaded log (kJ)"),
               ("ci95_hydraulic_energy_per_loaded_log_j", "95 % interval, energy per loaded log (kJ)"),
               ("solver_failures", "solver failures"), ("real_time_factor", "real-time factor"))
#: Metric keys of older result files → the result schema's name (:meth:`fidelity.episodes.EpisodeResult.to_dict`).
OLD_KEYS = {"mean_cycle_time_s": "mean_time_to_success_s"}


def current_keys(metrics: dict) -> dict:
    """``metrics`` with the keys of older result files (:data:`OLD_KEYS`) renamed to the result schema's."""
    return {OLD_KEYS.get(k, k): v for k, v in metrics.items()}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt



def _fmt(key: str, v) -> str:
    if v is None:  # an energy is None where an FMU function reports none (its interval: also where not recorded)
        return "not available" if key.endswith("_j") else "–"
    if isinstance(v, (list, tuple)) and key.endswith("_j"):
        return f"{v[0] / 1e3:.1f}–{v[1] / 1e3:.1f}"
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
    from matplotlib.ticker import MaxNLocator  # after _plt(): matplotlib's backend is chosen there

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
    ax.axhline(GOAL, color="r", lw=0.8, ls=":", label=f"{GOAL * 100:.0f} % goal")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # rounds and iterations are whole numbers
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


def pressure_plot(out: Path, relief_pressure_pa: float = crane_supply(DEFAULT_SPEC).relief_pressure_pa
                  ) -> Path | None:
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


def lowfi_path(args, task, checkpoint: Path, n: int, bar=None) -> np.ndarray:
    """Grapple path (n, T, 3) of the low-fi env on the same seeded initial states (first batch); ``bar``: a tqdm
    bar advanced per control step."""
    env = make_env(n, device="cpu", backend=args.lowfi_backend, task_config=task, seed=args.seed,
                   spec=load_machine(args.machine).spec)
    policy = load_policy(checkpoint, env)
    _, traces = run_episodes(env if bar is None else StepProgress(env, bar), policy, n, hydraulic=False)
    return traces["p_gb"]


def path_plot(out: Path, low: np.ndarray | None, control_dt_s: float) -> tuple[Path, dict]:
    """Grapple path of episode 1 (top view; height over time, one sample per control period ``control_dt_s``):
    the low-fi policy in the low-fi env and the Exudyn runs before/after fine-tuning; with the path RMSEs."""
    traces = {n: np.load(out / f"traces_{n}.npz")["p_gb"] for n in ("before", "after")}
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name, p in (("low-fi (low-fi policy)", low), ("Exudyn before", traces["before"]),
                    ("Exudyn after", traces["after"])):
        if p is None:
            continue
        ax[0].plot(p[0, :, 0], p[0, :, 1], label=name)
        ax[1].plot(np.arange(p.shape[1]) * control_dt_s, p[0, :, 2], label=name)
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


def videos(out: Path, fidelity: str, method: str, bar=None) -> dict:
    """``video_before.mp4`` / ``video_after.mp4``: episode 1 of each evaluation, rendered with the camera following
    the grapple, labelled with the fidelity, the phase and the simulated time; ``bar``: a tqdm bar advanced per
    frame."""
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
            frames = render_qpos(model, t["qpos"], *VIDEO_SIZE_PX, label=f"{fidelity}, {phase}", dt_s=dt_s,
                                 on_frame=None if bar is None else (lambda: bar.update(1)))
            path = out / f"video_{name}.mp4"
            write_video(frames, path, 1.0 / dt_s)
            result[name] = {"path": path.name, "error": None}
        except Exception as exc:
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


def portable_path(path, out: Path, root: Path = ROOT, cwd: Path | None = None) -> str | None:
    """``path`` as the report writes it: relative to the run folder ``out`` if it lies there, else relative to the
    repository ``root``, else as given. A relative ``path`` is taken relative to ``cwd`` (None: left as it is)."""
    if path is None:
        return None
    p = Path(path)
    if not p.is_absolute():
        if cwd is None:
            return str(path)
        p = (cwd / p).resolve()
    for base in (Path(out).resolve(), Path(root).resolve()):
        if p.is_relative_to(base):
            return str(p.relative_to(base))
    return str(path)


def portable_report(report: dict, out: Path, root: Path = ROOT, cwd: Path | None = None) -> dict:
    """``report`` with its file paths made :func:`portable_path`, the metric keys of older runs renamed
    (:func:`current_keys`) and no oracle success rate (None) for a DAgger round that had no oracle-driven episode
    (runs recorded 0.0 there)."""
    def fix(d: dict | None, *keys: str) -> None:
        for k in keys:
            if d is not None and d.get(k) is not None:
                d[k] = portable_path(d[k], out, root, cwd)

    report = json.loads(json.dumps(report))  # a deep copy
    for side in ("before", "after"):
        if isinstance(report.get(side), dict):
            report[side] = current_keys(report[side])
    fix(report, "checkpoint", "fmu")
    fix(report.get("before"), "checkpoint")
    fix(report.get("after"), "checkpoint")
    fix(report.get("config"), "checkpoint", "fmu", "fmu_map")
    for r in (report.get("finetune") or {}).get("rounds") or []:
        if r.get("episodes") is not None and r.get("learner_episodes") == r["episodes"]:
            r["oracle_success_strict"] = None
    return report


def _deployed(report: dict) -> str:
    ft = report["finetune"]
    sel = ft.get("selected") or {}
    if "iteration" not in sel:
        return ""
    if ft["method"] == "dagger":
        r = next((r for r in ft.get("rounds", []) if r.get("round") == sel["iteration"]), None)
        rates = (f"learner success paper {r['learner_success_paper']:.3f}, strict {r['learner_success_strict']:.3f}"
                 if r else f"score {sel['score']:.3f}")
        return (f" Deployed: the policy measured in round {sel['iteration']} (highest learner success, paper plus "
                f"strict; {rates}).")
    return (f" Deployed: the chunk ending at iteration {sel['iteration']} (highest training success, paper "
            f"{sel['score']:.3f}).")


def markdown(report: dict) -> str:
    """``report.md`` of a ``report.json``."""
    before, after, ft, cfg = report["before"], report["after"], report["finetune"], report["config"]
    ft_steps, lowfi_steps = ft["env_steps"], ft.get("lowfi_env_steps")
    if ft["method"] == "dagger":
        how = (f"{ft['iterations']} DAgger rounds (the last one only measures) × {ft['dagger_episodes']} episodes, "
               f"oracle-labelled, refit on them plus {cfg['anchor_episodes']} low-fi oracle demonstrations "
               f"({ft.get('anchor_lowfi_env_steps')} low-fi steps)")
    else:
        how = f"{ft['iterations']} PPO iterations × {ft['num_envs']} envs × {ft['num_steps_per_env']} steps"
    goal = f"{GOAL * 100:.0f} %"
    zero_shot = (f" The zero-shot policy already met the goal before fine-tuning (paper "
                 f"{before['success_rate_paper']:.3f} ≥ {GOAL:.2f}); fine-tuning had to keep it."
                 if before["success_rate_paper"] >= GOAL else "")
    lines = [f"# Sim-to-sim transfer: {report['fidelity']}", "",
             f"Policy `{report['checkpoint']}` → fine-tuned `{report['finetuned_checkpoint']}` ({ft_steps} Exudyn env "
             f"steps, {how}"
             + (f"; {100 * ft_steps / lowfi_steps:.2f} % of the low-fi budget of {lowfi_steps}" if lowfi_steps else "")
             + ")." + _deployed(report), "",
             f"Episodes: {before['episodes']} seeded (seed {cfg['seed']}), {report['task']['episode_steps']} steps "
             f"each. Goal ≥ {goal} (paper criterion) after fine-tuning: "
             f"**{'reached' if report['goal_reached'] else 'not reached'}**.{zero_shot}",
             "", "| metric | before (zero-shot) | after fine-tuning |", "|---|---|---|"]

    def cell(metrics: dict, key: str) -> str:
        metrics = current_keys(metrics)
        return _fmt(key, metrics[key]) if key in metrics else "not recorded"

    for key, label in METRIC_ROWS:
        lines.append(f"| {label} | {cell(before, key)} | {cell(after, key)} |")
    fr = lambda d: ", ".join(f"{k} {v}" for k, v in d["failure_reasons"].items() if v)  # noqa: E731
    rmse = report["grapple_path_rmse_vs_lowfi_m"]
    vids = report["videos"]
    wall = report["wall_time_s"]
    machine = report.get("machine") or {}
    lines += [f"| outcomes | {fr(before)} | {fr(after)} |",
              f"| grapple-path RMSE vs low-fi (m) | {_fmt('', rmse['before'])} | {_fmt('', rmse['after'])} |", "",
              "Success: *paper* — the log's centre within 0.82 m of the target at the end of the episode; *strict* — "
              "the log released, at rest, inside the bunk. They are different sets of episodes, so either rate can be "
              "the higher one. Intervals: Wilson 95 % for the rates; energy per loaded log: percentile bootstrap "
              "95 % over the episodes.", "",
              "Plots: " + ", ".join(f"`{v}`" for v in report["plots"].values() if v) + ".", "",
              "Videos: " + "; ".join(f"{k}: `{v['path']}`" if v["path"] else f"{k}: not written ({v['error']})"
                                     for k, v in vids.items()) + ".", "",
              "Hydraulic energy: pump energy integrated over every coupling step of the evaluation episodes, per "
              "loaded log (paper criterion).", "",
              "Wall time (s): " + ", ".join(f"{k} {v:.0f}" for k, v in wall.items())
              + f"; total {sum(wall.values()):.0f} s"
              + (f" on {machine['cpu']} ({machine['cpu_cores']} cores)" if machine.get("cpu") else "") + "."]
    return "\n".join(lines) + "\n"


def write_report(args, task, meta: dict, checkpoint: Path, progress: dict) -> dict:
    """Plots, low-fi grapple path, videos, ``report.json`` and ``report.md`` of a finished run in ``args.out``
    (a progress bar on stderr unless ``args.no_progress``)."""
    t0 = time.time()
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
    n = min(args.episodes, args.num_envs)
    frames = 0 if args.no_video else sum(np.load(out / f"traces_{k}.npz")["qpos"].shape[0]
                                         for k in ("before", "after"))
    # units: the two plots before the low-fi run, its control steps, the grapple-path plot, the video frames
    with progress_bar(3 + task.episode_steps + frames, "report: plots, low-fi path, videos", "step",
                      not getattr(args, "no_progress", False)) as bar:
        plots = {"success_vs_iteration": success_curve(out, before, after, progress["iterations_done"], per_it,
                                                       dagger, best_at).name}
        pp = pressure_plot(out, crane_supply(load_machine(args.machine).spec).relief_pressure_pa)
        plots["pressure_traces"] = pp.name if pp else None
        bar.update(2)
        try:
            low = lowfi_path(args, task, checkpoint, n, bar)
            low_err = None
        except Exception as exc:
            low, low_err = None, str(exc)[:300]
        bar.n = 2 + task.episode_steps
        bar.refresh()
        gp, rmse = path_plot(out, low, task.control_dt_s)
        plots["grapple_path"] = gp.name
        bar.update(1)
        fidelity_label = {"ideal": "Exudyn, ideal actuators", "hydraulic": "Exudyn, hydraulic actuators",
                          "fmu": "Exudyn, FMU actuators"}[args.actuators]
        vids = (videos(out, fidelity_label, "DAgger" if dagger else "PPO", bar) if not args.no_video else
                {"before": {"path": None, "error": "--no-video"}, "after": {"path": None, "error": "--no-video"}})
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
                     "selected": {"file": progress.get("finetuned_from_file", "last.pt"),
                                  **(progress.get("best") or {})}},
        "goal_reached": after["success_rate_paper"] >= GOAL,
        "grapple_path_rmse_vs_lowfi_m": rmse, "lowfi_path_error": low_err,
        "plots": plots, "videos": vids,
        "wall_time_s": {**progress["wall_time_s"], "report": time.time() - t0}, **provenance("cpu"),
    }
    report = portable_report(report, out, cwd=Path.cwd())
    atomic_write_json(out / "report.json", report)
    atomic_write_text(out / "report.md", markdown(report))
    return report


def rebuild(out: Path, root: Path = ROOT) -> dict:
    """Rewrite ``out/report.json`` (:func:`portable_report`; absolute paths under ``root``, the repository the run
    was made in, become relative), ``out/report.md`` and — with ``out/metrics.csv`` — ``out/success_vs_iteration.png``
    from the run folder's ``report.json``; returns the report."""
    report = portable_report(json.loads((out / "report.json").read_text()), out, root)
    ft = report["finetune"]
    if (out / "metrics.csv").exists() and report.get("plots", {}).get("success_vs_iteration"):
        dagger = ft["method"] == "dagger"
        per_it = (ft["dagger_episodes"] * report["task"]["episode_steps"] if dagger
                  else ft["num_steps_per_env"] * ft["num_envs"])
        sel = ft.get("selected") or {}
        success_curve(out, report["before"], report["after"], ft["iterations"], per_it, dagger,
                      sel.get("iteration") if sel.get("file") != "last.pt" else None)
    atomic_write_json(out / "report.json", report)
    atomic_write_text(out / "report.md", markdown(report))
    return report


def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python -m transfer.report",
                           description="Rebuild a finished fine-tuning run's report.md (and report.json, "
                                       "success_vs_iteration.png) from its report.json.")
    p.add_argument("run", type=Path, help="the run folder (holds report.json)")
    p.add_argument("--repo", type=Path, default=ROOT,
                   help="the repository the run was made in: absolute paths under it are written relative to it")
    args = p.parse_args(argv)
    with cli.refusing():
        if not (args.run / "report.json").is_file():
            raise cli.CliError(f"{args.run} holds no report.json (not a finished transfer.finetune run)")
        cli.refuse_unwritable_dir(args.run, "run")
    rebuild(args.run, args.repo)
    print(f"wrote {args.run / 'report.md'}, {args.run / 'report.json'}")


if __name__ == "__main__":
    main()
