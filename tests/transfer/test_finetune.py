"""transfer.finetune end to end on 2 Exudyn envs × few iterations (short episodes), resume, determinism, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from transfer import finetune as ft

SMALL = ["--num-envs", "2", "--workers", "0", "--episodes", "2", "--episode-steps", "20", "--iterations", "2",
         "--chunk", "1", "--num-steps-per-env", "8", "--no-progress", "--lowfi-backend", "mjc", "--method", "ppo"]
# --method dagger: 2 refit rounds + 1 measuring round of 2 episodes each, an anchor of 2 low-fi demonstrations
DAGGER = [*SMALL[:-2], "--method", "dagger", "--dagger-rounds", "2", "--dagger-episodes", "2", "--anchor-episodes",
          "2", "--dagger-epochs", "2", "--no-video"]


def _args(ckpt: Path, out: Path, *extra: str):
    return ft.build_parser().parse_args(["--checkpoint", str(ckpt), "--out", str(out), *SMALL, *extra])


def test_end_to_end_with_resume(lowfi_checkpoint, tmp_path):
    out = tmp_path / "ft"
    first = ft.run(_args(lowfi_checkpoint, out, "--max-chunks", "1"))  # "killed" after one chunk
    assert first["phase"] == "finetune" and first["iterations_done"] == 1 and not first["done"]
    assert (out / "last.pt").exists() and not (out / "report.json").exists()
    before = first["before"]
    final = ft.run(_args(lowfi_checkpoint, out))  # the same command continues
    assert final["done"] and final["iterations_done"] == 2
    assert final["before"] == before  # the zero-shot phase is not redone
    for name in ("finetuned.pt", "finetuned.json", "report.json", "report.md", "success_vs_iteration.png",
                 "pressure_traces.png", "grapple_path.png", "metrics.csv"):
        assert (out / name).stat().st_size > 0, name
    rep = json.loads((out / "report.json").read_text())
    for phase in ("before", "after"):
        m = rep[phase]
        for key in ("success_rate_paper", "success_rate_strict", "ci95_paper", "episodes", "mean_time_to_success_s",
                    "failure_reasons", "peak_pressure_pa", "hydraulic_energy_per_loaded_log_j"):
            assert key in m, (phase, key)
        assert m["episodes"] == 2 and len(m["ci95_paper"]) == 2
        assert m["peak_pressure_max_pa"] > 1e5  # hydraulics hold the crane against gravity
        assert m["hydraulic_energy_j"] > 0  # pump energy integrated over the coupling steps
    assert rep["finetune"]["env_steps"] == 2 * 2 * 8
    assert rep["grapple_path_rmse_vs_lowfi_m"]["before"] is not None
    for v in rep["videos"].values():  # offscreen rendering works headless (EGL), see tests/fidelity/test_render.py
        assert v["path"] and (out / v["path"]).stat().st_size > 0, v
    from policies.checkpoint import validate_checkpoint

    validate_checkpoint(out / "finetuned.pt")
    with pytest.raises(ft.TransferError, match="finished run"):
        ft.run(_args(lowfi_checkpoint, out))


def test_zero_shot_evaluation_is_deterministic(lowfi_checkpoint):
    from policies.evaluate import load_policy
    from transfer.evaluation import run_episodes

    args = _args(lowfi_checkpoint, Path("/nonexistent"))
    task = ft.task_config({}, 15)
    results = []
    for _ in range(2):
        env = ft.make_exudyn_env(args, task, 2)
        try:
            m, t = run_episodes(env, load_policy(lowfi_checkpoint, env), 2)
        finally:
            env.close()
        results.append((m, t))
    (m1, t1), (m2, t2) = results
    for k in ("success_rate_paper", "failure_reasons", "peak_pressure_pa", "hydraulic_energy_j"):
        assert m1[k] == m2[k]
    assert np.array_equal(t1["p_gb"], t2["p_gb"]) and np.array_equal(t1["pressures"], t2["pressures"])


def _fails(argv, match):
    with pytest.raises(SystemExit, match=match):
        ft.main(argv)


def test_bad_input(lowfi_checkpoint, tmp_path):
    if not ft.SHIPPED.exists():  # no arguments: names the missing shipped policy
        _fails(["--out", str(tmp_path / "a")], "no shipped low-fidelity policy")
    bad = tmp_path / "bad.pt"  # another observation layout
    data = torch.load(lowfi_checkpoint, weights_only=True)
    sd = data["actor_state_dict"]
    k = next(k for k, v in sd.items() if k.endswith("weight") and v.ndim == 2)
    sd[k] = torch.zeros(sd[k].shape[0], 40)
    torch.save(data, bad)
    _fails(["--checkpoint", str(bad), "--out", str(tmp_path / "b")], "40 observations")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "c"), "--num-envs", "64", "--workers",
            "2"], "more than 2 worker")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--fmu", str(tmp_path / "no.fmu"),
            "--fmu-map", str(tmp_path / "no.toml")], "FMU .* does not exist")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--fmu", str(bad)],
           "both --fmu")
    toml = tmp_path / "m.toml"
    toml.write_text("this is not = [toml\n")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--fmu", str(bad),
            "--fmu-map", str(toml)], "FMU/mapping problem")
    machine = ft.ROOT / "hydraulics" / "fmus" / "reference_machine.toml"  # --fmu replaces a single-FMU file's FMU
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--fmu", str(bad),
            "--fmu-map", str(machine)], "FMU/mapping problem: .*machine mapping, whose functions name their FMUs")
    missing = tmp_path / "machine.toml"  # --fmu-map alone (implies --actuators fmu): every FMU is validated first
    missing.write_text('[functions.boom_lift]\nfmu = "missing.fmu"\n[functions.boom_lift.inputs]\n'
                       'valve_command = "u"\nposition = "s"\nvelocity = "v"\n[functions.boom_lift.outputs]\n'
                       'force = "F"\n')
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--fmu-map", str(missing)],
           "FMU/mapping problem: FMU file not found: .*missing.fmu")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "d"), "--actuators", "ideal",
            "--fmu-map", str(missing)], "need --actuators fmu")
    full = tmp_path / "e"
    full.mkdir()
    (full / "something.txt").write_text("x")
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(full)], "--force")
    assert not (full / "progress.json").exists()  # nothing started


def test_eval_only_writes_the_zero_shot_metrics(lowfi_checkpoint, tmp_path):
    """--eval-only plays the same seeded episodes as a fine-tuning run's zero-shot phase and trains nothing."""
    out = tmp_path / "ev"
    ft.main(["--checkpoint", str(lowfi_checkpoint), "--out", str(out), "--eval-only", *SMALL])
    rep = json.loads((out / "eval.json").read_text())
    assert rep["fidelity"] == "exudyn-hydraulic" and rep["metrics"]["episodes"] == 2
    assert rep["metrics"]["peak_pressure_max_pa"] > 1e5 and not (out / "last.pt").exists()
    ref = ft.run(_args(lowfi_checkpoint, tmp_path / "ft", "--max-chunks", "1"))["before"]
    for k in ("success_rate_paper", "failure_reasons", "peak_pressure_pa", "hydraulic_energy_j"):
        assert rep["metrics"][k] == ref[k], k


def test_finetuning_worlds_do_not_replay_the_evaluation_episodes(lowfi_checkpoint):
    """The evaluation draws its initial states from --seed, the fine-tuning worlds from --seed + TRAIN_SEED_OFFSET."""
    args = _args(lowfi_checkpoint, Path("/nonexistent"))
    task = ft.task_config({}, 15)
    starts = []
    for off in (0, ft.TRAIN_SEED_OFFSET):
        env = ft.make_exudyn_env(args, task, 2, seed_offset=off)
        try:
            starts.append(env.sim.state().p_l.clone())
        finally:
            env.close()
    assert not torch.allclose(starts[0], starts[1], atol=1e-3)


def test_init_std_resets_the_starting_action_std(lowfi_checkpoint, tmp_path):
    """A clone arrives with the imitation's std; --init-std sets the exploration noise the fine-tune starts from
    (critic-only iterations leave it untouched, so it is still exactly there afterwards)."""
    before = torch.load(lowfi_checkpoint, weights_only=True)["actor_state_dict"]["distribution.std_param"]
    assert not torch.allclose(before, torch.full_like(before, 0.3))
    out = tmp_path / "std"
    ft.run(_args(lowfi_checkpoint, out, "--init-std", "0.3", "--critic-warmup", "2", "--no-video"))
    std = torch.load(out / "last.pt", weights_only=True)["actor_state_dict"]["distribution.std_param"]
    torch.testing.assert_close(std, torch.full_like(std, 0.3))
    _fails(["--checkpoint", str(lowfi_checkpoint), "--out", str(tmp_path / "bad"), "--init-std", "0"], "--init-std")


def test_lowfi_budget_from_checkpoint_metadata():
    """The 10 % budget is measured against what made the checkpoint: PPO steps (+ a warm start's), or a clone's."""
    from transfer.report import lowfi_env_steps

    ppo = {"num_envs": 1024, "iteration": 19, "ppo": {"num_steps_per_env": 32}}
    assert lowfi_env_steps(ppo) == 1024 * 32 * 19
    assert lowfi_env_steps({**ppo, "provenance": {"warm_start_env_steps": 1_228_800}}) == 1024 * 32 * 19 + 1_228_800
    assert lowfi_env_steps({"method": "behaviour cloning of fidelity.oracle", "env_steps": 1_228_800}) == 1_228_800
    assert lowfi_env_steps({}) is None


def test_dagger_end_to_end_with_resume(lowfi_checkpoint, tmp_path):
    """--method dagger: oracle-labelled Exudyn rounds with halving beta, refits on anchor + Exudyn samples, a last
    measuring round; resumable per round; the report counts the Exudyn steps against the low-fi budget."""
    out = tmp_path / "dg"
    args = lambda *extra: ft.build_parser().parse_args(  # noqa: E731
        ["--checkpoint", str(lowfi_checkpoint), "--out", str(out), *DAGGER, *extra])
    first = ft.run(args("--max-chunks", "1"))  # "killed" after one round
    assert first["phase"] == "finetune" and first["iterations_done"] == 1 and (out / "dagger_data.pt").exists()
    round0 = first["dagger_rounds"][0]
    final = ft.run(args())
    assert final["done"] and final["iterations_done"] == 3 and final["dagger_rounds"][0] == round0
    rounds = final["dagger_rounds"]
    assert [r["beta"] for r in rounds] == [0.5, 0.25, 0.0]
    assert [r["env_steps"] for r in rounds] == [40, 80, 120]  # 2 episodes x 20 steps per round
    assert [r.get("samples") for r in rounds] == [40, 80, None]  # the measuring round adds nothing
    assert rounds[-1]["learner_episodes"] == 2  # beta 0: the refit policy drives every world
    data = torch.load(out / "dagger_data.pt", weights_only=True)
    assert data["anchor_obs"].shape == (40, 53) and data["obs"].shape == (80, 53)
    assert data["act"].abs().max() <= 1.0  # oracle labels are normalized actions
    rep = json.loads((out / "report.json").read_text())
    f = rep["finetune"]
    assert f["method"] == "dagger" and f["env_steps"] == 120 and f["anchor_lowfi_env_steps"] == 40
    assert f["fraction_of_lowfi_budget"] == pytest.approx(120 / f["lowfi_env_steps"])
    assert rep["after"]["episodes"] == 2 and "dagger round" in (out / "report.md").read_text().lower()
    start = torch.load(lowfi_checkpoint, weights_only=True)["actor_state_dict"]
    tuned = torch.load(out / "finetuned.pt", weights_only=True)["actor_state_dict"]
    changed = [k for k in start if "mlp" in k and not torch.equal(start[k], tuned[k])]
    norm = [k for k in start if "normalizer" in k and not torch.equal(start[k], tuned[k])]
    assert changed and not norm  # the refit moved the actor; the low-fi observation normalizer stayed frozen


def test_demo_budget_by_default_full_budget_one_flag_away():
    """No flags: the demo budget; --full: the full one for every budget flag not given explicitly (either order)."""
    parse = ft.build_parser().parse_args
    keys = tuple(ft.FULL_BUDGET)
    assert {k: getattr(parse([]), k) for k in keys} == ft.DEMO_BUDGET
    assert {k: getattr(parse(["--full"]), k) for k in keys} == ft.FULL_BUDGET
    for argv in (["--episodes", "8", "--full"], ["--full", "--episodes", "8"]):
        a = parse(argv)
        assert a.episodes == 8 and a.dagger_rounds == ft.FULL_BUDGET["dagger_rounds"], argv
    assert all(ft.DEMO_BUDGET[k] < ft.FULL_BUDGET[k] for k in keys)
