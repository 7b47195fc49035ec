"""PPO training, checkpoints, resume, evaluation JSON, export parity and bad input (CPU, tiny budgets)."""

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from fidelity.lowfi.env import make_env
from policies import evaluate as ev
from policies import train as tr
from policies.checkpoint import CheckpointError, validate_checkpoint
from policies.config import PPOConfig
from policies.distributed import DistributedOnPolicyRunner
from policies.envs import RewardScaledEnv


def run_train(out: Path, *extra: str) -> dict:
    args = tr.build_parser().parse_args(["--device", "cpu", "--num-envs", "32", "--out", str(out), *extra])
    return tr.train(args)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    run_train(out, "--stage-iterations", "40", "4", "--chunk", "20", "--seed", "1")
    return out


def _col(out: Path, key: str) -> list[float]:
    with open(out / "metrics.csv", newline="") as f:
        return [float(r[key]) for r in csv.DictReader(f) if r.get(key) not in (None, "")]


def test_short_training_improves_return(trained):
    ret = _col(trained, "Train/mean_reward")  # mean episode return of the stage-1 reward (r1 + r2)
    assert len(ret) >= 30
    assert sum(ret[-5:]) / 5 > 1.3 * sum(ret[:5]) / 5
    progress = json.loads((trained / "progress.json").read_text())
    assert progress["done"] and progress["iterations_done"] == 44
    assert progress["stage_switch_env_steps"] == [40 * 32 * 32]  # switch logged at the stage boundary
    assert (trained / "curve.png").stat().st_size > 5000
    assert set(_col(trained, "stage")) == {0.0, 1.0}


def test_checkpoint_roundtrip_gives_identical_actions(trained):
    from fidelity.lowfi.env import make_env

    env = make_env(4, seed=3)
    obs = env.get_observations()
    p1 = ev.load_policy(trained / "last.pt", env)
    p2 = ev.load_policy(trained / "last.pt", env)
    with torch.inference_mode():
        assert torch.equal(p1(obs), p2(obs))
        assert p1(obs).shape == (4, 6)


def test_resume_continues_iteration_count(tmp_path):
    out = tmp_path / "r"
    first = run_train(out, "--stage-iterations", "4", "4", "--chunk", "2", "--max-chunks", "1")
    assert first["iterations_done"] == 2 and not first.get("done")
    second = run_train(out, "--stage-iterations", "4", "4", "--chunk", "2")
    assert second["done"] and second["iterations_done"] == 8
    iters = [int(x) for x in _col(out, "iteration")]
    assert iters == sorted(set(iters)) and iters[-1] == 7  # continued, no restart from 0


def test_same_seed_same_training(tmp_path):
    """CPU training is reproducible: same --seed → identical logged rewards and weights; another seed differs."""
    def run(name: str, seed: str) -> tuple[list[float], dict]:
        out = tmp_path / name
        run_train(out, "--num-envs", "8", "--stage-iterations", "3", "3", "--chunk", "3", "--seed", seed)
        return _col(out, "reward/r1"), torch.load(out / "last.pt", weights_only=True)["actor_state_dict"]

    (r_a, w_a), (r_b, w_b), (r_c, w_c) = run("a", "5"), run("b", "5"), run("c", "6")
    assert r_a == r_b and len(r_a) == 6
    assert all(torch.equal(w_a[k], w_b[k]) for k in w_a)
    assert r_a != r_c and not all(torch.equal(w_a[k], w_c[k]) for k in w_a)


def test_evaluate_json_schema(trained, tmp_path):
    out = tmp_path / "eval.json"
    ev.main(["--checkpoint", str(trained / "last.pt"), "--episodes", "4", "--json", str(out)])
    data = json.loads(out.read_text())
    for key in ("episodes", "success_rate_paper", "success_rate_strict", "ci95_paper", "failure_reasons", "scenario"):
        assert key in data
    assert data["episodes"] == 4 and len(data["ci95_paper"]) == 2 and sum(data["failure_reasons"].values()) == 4


def test_export_matches_checkpoint(trained, tmp_path):
    import numpy as np
    import onnx
    from onnx.reference import ReferenceEvaluator

    from fidelity.lowfi.env import make_env
    from policies.export import export

    written = export(trained / "last.pt", tmp_path)
    jit_path, onnx_path = written[:2]
    assert [p.name for p in written[:2]] == ["policy_jit.pt", "policy.onnx"]
    assert sorted(written) == sorted(tmp_path.iterdir())  # every file it wrote is listed
    env = make_env(3, seed=4)
    obs = env.get_observations()
    with torch.inference_mode():
        ref = ev.load_policy(trained / "last.pt", env)(obs)
    jit = torch.jit.load(str(jit_path))
    assert torch.allclose(jit(obs["policy"]), ref, atol=1e-5)
    sess = ReferenceEvaluator(onnx.load(str(onnx_path)))
    name = sess.input_names[0]
    out = sess.run(None, {name: obs["policy"].numpy().astype(np.float32)})[0]
    assert np.allclose(out, ref.numpy(), atol=1e-4)


def test_bad_inputs(tmp_path, trained):
    with pytest.raises(SystemExit, match="does not exist"):
        ev.main(["--checkpoint", str(tmp_path / "missing.pt"), "--episodes", "1"])
    other = {k: v for k, v in torch.load(trained / "last.pt", weights_only=True).items()}
    actor = dict(other["actor_state_dict"])
    first = next(k for k, v in actor.items() if k.endswith("weight") and v.ndim == 2)
    actor[first] = torch.zeros(actor[first].shape[0], 60)  # a 60-observation layout (the paper code's variant)
    other["actor_state_dict"] = actor
    bad = tmp_path / "other_layout.pt"
    torch.save(other, bad)
    with pytest.raises(CheckpointError, match="expects 60 observations"):
        validate_checkpoint(bad)
    with pytest.raises(SystemExit) as exc:
        ev.build_parser().parse_args(["--slope", "3"])  # unknown scenario flag
    assert exc.value.code == 2
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be read"):
        validate_checkpoint(tmp_path / "junk.pt")


def test_behaviour_cloning_warm_start(tmp_path):
    """The oracle-cloned actor imitates the oracle (loss falls) and PPO can start from it."""
    from policies import pretrain

    pretrain.main(["--device", "cpu", "--num-envs", "8", "--episodes", "8", "--epochs", "8", "--out", str(tmp_path)])
    meta = json.loads((tmp_path / "bc.json").read_text())
    assert meta["samples"] == 8 * 300 and meta["mse_per_epoch"][-1] < 0.7 * meta["mse_per_epoch"][0]
    data = validate_checkpoint(tmp_path / "bc.pt")
    assert torch.allclose(data["actor_state_dict"]["distribution.std_param"], torch.full((6,), 0.2))
    out = tmp_path / "ppo"
    progress = run_train(out, "--stage-iterations", "2", "1", "--chunk", "1", "--init-from", str(tmp_path / "bc.pt"),
                         "--critic-warmup", "2")
    assert progress["done"]
    # during the 2 warm-up iterations only the critic learnt: the stage-0 checkpoint still holds the cloned actor
    bc = torch.load(tmp_path / "bc.pt", weights_only=True)
    warm = torch.load(out / "best_stage0.pt", weights_only=True)
    assert all(torch.equal(bc["actor_state_dict"][k], v) for k, v in warm["actor_state_dict"].items()
               if "normalizer" not in k)
    assert not all(torch.equal(bc["critic_state_dict"][k], v) for k, v in warm["critic_state_dict"].items())
    assert json.loads((out / "last.json").read_text())["init_from"].endswith("bc.pt")


def test_dagger_rounds_and_start_stage(tmp_path):
    """DAgger rounds add learner-visited, oracle-labelled samples; PPO can then start at the final stage."""
    from policies import pretrain

    pretrain.main(["--device", "cpu", "--num-envs", "8", "--episodes", "8", "--epochs", "4", "--dagger-rounds", "2",
                   "--dagger-episodes", "8", "--out", str(tmp_path)])
    meta = json.loads((tmp_path / "bc.json").read_text())
    assert meta["method"].startswith("DAgger")
    assert [r.get("samples") for r in meta["dagger_rounds"]] == [16 * 300, 24 * 300, None]
    assert meta["env_steps"] == 32 * 300  # demonstrations + 2 rounds + the final measuring rollout
    assert [r["beta"] for r in meta["dagger_rounds"]] == [0.5, 0.25, 0.0]
    assert meta["dagger_rounds"][-1]["learner_episodes"] == 8 and meta["selected_round"] in (0, 1, 2)
    for r in meta["dagger_rounds"]:
        assert 0.0 <= r["learner_success_paper"] <= 1.0 and r["learner_episodes"] <= 8
    out = tmp_path / "ppo"
    progress = run_train(out, "--stage-iterations", "3", "2", "--chunk", "1", "--init-from", str(tmp_path / "bc.pt"),
                         "--start-stage", "1", "--schedule", "fixed", "--lr", "1e-4", "--entropy-coef", "0")
    assert progress["done"] and progress["iterations_done"] == 2  # stage 0 skipped, only stage 1's 2 iterations
    assert set(progress["best"]) == {"1"}
    last = json.loads((out / "last.json").read_text())
    assert last["start_stage"] == 1 and last["ppo"]["schedule"] == "fixed" and last["ppo"]["entropy_coef"] == 0.0
    # the warm-started actor's observation statistics are frozen; the fresh critic's adapt
    bc = torch.load(tmp_path / "bc.pt", weights_only=True)
    ft = torch.load(out / "last.pt", weights_only=True)
    norm_keys = [k for k in bc["actor_state_dict"] if "normalizer" in k]
    assert norm_keys and all(torch.equal(bc["actor_state_dict"][k], ft["actor_state_dict"][k]) for k in norm_keys)
    assert int(ft["critic_state_dict"]["obs_normalizer.count"]) > 0
    with pytest.raises(SystemExit, match="needs a warm start"):
        run_train(tmp_path / "bad", "--start-stage", "1")


def test_select_validates_chunk_checkpoints(trained, tmp_path):
    """policies.select evaluates the top chunk checkpoints on validation episodes and copies the winner."""
    from policies import select
    from policies.checkpoint import state_digest

    select.main(["--run", str(trained), "--top", "2", "--episodes", "4", "--seed", "5", "--device", "cpu"])
    summary = json.loads((trained / "selection.json").read_text())
    names = [r["checkpoint"] for r in summary["results"]]
    assert all(n.startswith("model_") for n in names[:2])
    scores = [r["train_score"] for r in summary["results"][:2]]
    assert scores[0] >= scores[1]  # ranked by their chunk's training score
    # every candidate is a different policy (best_stage1/last duplicate the final chunk checkpoint: skipped)
    def digest(path):
        return state_digest(torch.load(path, weights_only=True)["actor_state_dict"])

    digests = {digest(trained / n) for n in names}
    assert len(digests) == len(names)
    assert digests == {digest(p) for p, _, _ in select.candidates(trained, 2)}  # no distinct policy left out
    win = summary["winner"]
    assert win["success_rate_paper"] == max(r["success_rate_paper"] for r in summary["results"])
    assert torch.equal(torch.load(trained / "validated.pt", weights_only=True)["actor_state_dict"]["mlp.0.weight"],
                       torch.load(trained / win["checkpoint"], weights_only=True)["actor_state_dict"]["mlp.0.weight"])
    assert json.loads((trained / "validated.json").read_text())["validation"]["episodes"] == 4
    with pytest.raises(SystemExit, match="not a policies.train run"):
        select.main(["--run", str(tmp_path)])


def test_init_critic_takes_the_critic(trained, tmp_path):
    """--init-critic continues a PPO policy with its value function (a negligible lr keeps both unchanged)."""
    src = torch.load(trained / "last.pt", weights_only=True)
    for flag, same in ((["--init-critic"], True), ([], False)):
        out = tmp_path / f"c{len(flag)}"
        run_train(out, "--stage-iterations", "1", "1", "--chunk", "1", "--init-from", str(trained / "last.pt"),
                  "--start-stage", "1", "--schedule", "fixed", "--lr", "1e-12", *flag)
        got = torch.load(out / "last.pt", weights_only=True)["critic_state_dict"]
        w = [k for k in got if k.endswith("weight")]
        assert all(torch.allclose(src["critic_state_dict"][k], got[k], atol=1e-6) for k in w) is same
        assert json.loads((out / "last.json").read_text())["init_critic"] is same


def test_domain_randomization_env_has_rough_ground():
    from fidelity.env import ROUGH_TERRAIN_CUBES
    from fidelity.task import TaskConfig
    from policies.envs import make_training_env

    env = make_training_env(8, "cpu", TaskConfig(), 0, domain_randomization=True)
    assert len(env.sim.index.rough_geoms) == ROUGH_TERRAIN_CUBES
    r = env.randomization
    assert r.rough_height_m == (0.0, 0.3) and r.incline_deg == (0.0, 10.0) and r.log_radius_scale == (0.5, 1.5)
    # a share of the worlds keeps the nominal scene: spec log, flat ground (cubes flush), upright gravity
    p = r.sample(env.spec, 4000, "cpu", torch.Generator().manual_seed(0), ROUGH_TERRAIN_CUBES)
    nominal = (p.log_radius_m == env.spec.log.radius_m) & (p.ground_z_m == 0) & (p.gravity_m_s2[:, 2] == -9.81) \
        & (p.rough_top_m == 0).all(dim=1)
    assert abs(nominal.float().mean().item() - r.nominal_fraction) < 0.03
    assert (p.rough_top_m[~nominal] > 0).all() and (p.log_radius_m[~nominal] != env.spec.log.radius_m).all()


def test_actuator_randomization_training_env_and_scenario_flags():
    """--actuator-dr adds the slow-actuator ranges to the (scene) DR or to the nominal scene; the evaluator's
    slow-actuator scenario flags map to fixed ranges and reject values outside (0.05–1, 0–2 s)."""
    from fidelity.task import TaskConfig
    from policies.envs import ACTUATOR_DR, make_training_env

    env = make_training_env(4, "cpu", TaskConfig(), 0, actuator_randomization=True)
    r = env.randomization
    assert r.actuator_rate_scale == ACTUATOR_DR["actuator_rate_scale"] and r.log_radius_scale == (1.0, 1.0)
    both = make_training_env(4, "cpu", TaskConfig(), 0, domain_randomization=True, actuator_randomization=True)
    assert both.randomization.rough_height_m == (0.0, 0.3)
    assert both.randomization.actuator_lag_s == ACTUATOR_DR["actuator_lag_s"]
    scen, rand, _ = ev.scenario_from_args(ev.build_parser().parse_args(["--actuator-rate-scale", "0.5"]))
    assert scen == {"actuator_rate_scale": 0.5} and rand.actuator_rate_scale == (0.5, 0.5)
    with pytest.raises(SystemExit, match="outside the supported range"):
        ev.scenario_from_args(ev.build_parser().parse_args(["--actuator-rate-scale", "1.5"]))


def test_dart_noise_perturbs_crane_functions_only_and_labels_stay_clean():
    """DART demonstrations: the executed action is the oracle's label + N(0, σ²) on the five crane functions (the
    grapple is not perturbed) while the oracle is grasping (phases up to CLOSE) and clean afterwards; the recorded
    label is the clean oracle action for the state actually visited."""
    from fidelity.lowfi.env import make_env
    from fidelity.oracle import CLOSE, Oracle
    from policies import pretrain

    env = make_env(8, device="cpu", seed=3)
    executed: list[torch.Tensor] = []
    relabel: list[torch.Tensor] = []
    phases: list[torch.Tensor] = []
    shadow = Oracle(env.num_envs, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    step = env.step

    def spy(action):
        relabel.append(shadow.act(env.sim.state()).float())  # the memoryless oracle's label for this state
        phases.append(shadow.phase.clone())
        executed.append(action.clone())
        return step(action)

    env.step = spy
    gen = torch.Generator().manual_seed(0)
    obs, labels, stats = pretrain.collect_demonstrations(env, 8, progress=False, noise_std=0.3, generator=gen)
    assert stats["noise_std"] == 0.3 and labels.shape == (8 * 300, 6)
    torch.testing.assert_close(labels, torch.cat(relabel))  # labels: clean oracle actions of the visited states
    diff, grasping = torch.cat(executed) - labels, torch.cat(phases) <= CLOSE
    assert 600 < int(grasping.sum()) < 8 * 300 - 300  # both kinds of steps occur
    inside = (torch.cat(executed).abs() < 0.999)  # clamping at ±1 shrinks the noise; measure where it did not
    for k in range(5):
        d = diff[inside[:, k] & grasping, k]
        assert d.numel() > 500 and abs(float(d.std()) - 0.3) < 0.03 and abs(float(d.mean())) < 0.03
    assert torch.equal(diff[~grasping], torch.zeros_like(diff[~grasping]))  # gripped, carrying, releasing: clean
    assert torch.equal(diff[:, 5], torch.zeros_like(diff[:, 5]))


def test_dr_demonstrations_on_a_level_machine():
    """pretrain --dr --dr-max-incline-deg 0: the scene DR ranges with the inclination range narrowed to level
    (the oracle cannot load on an inclined machine); out-of-range values and the flag without --dr are refused."""
    from fidelity.task import TaskConfig
    from policies import pretrain
    from policies.envs import make_training_env

    env = make_training_env(2, "cpu", TaskConfig(), 0, domain_randomization=True, dr_max_incline_deg=0.0)
    r = env.randomization
    assert r.incline_deg == (0.0, 0.0) and r.log_radius_scale == (0.5, 1.5) and r.ground_z_m == (0.0, 1.0)
    assert make_training_env(2, "cpu", TaskConfig(), 0, domain_randomization=True).randomization.incline_deg[1] > 0
    with pytest.raises(ValueError, match="dr_max_incline_deg"):
        make_training_env(2, "cpu", TaskConfig(), 0, domain_randomization=True, dr_max_incline_deg=45.0)
    with pytest.raises(SystemExit):
        pretrain.main(["--device", "cpu", "--dr-max-incline-deg", "0", "--out", "/nonexistent/x"])


def test_runner_architecture_printed_once_per_configuration(capsys, monkeypatch):
    """With the library output on (``--verbose``), rsl-rl prints the observation sets and the actor/critic each time
    a runner is built (a transfer run builds four); a second runner of the same configuration in the process is
    silent, another configuration prints."""
    import rsl_rl.algorithms.ppo
    import rsl_rl.utils.utils

    for module in (rsl_rl.algorithms.ppo, rsl_rl.utils.utils):  # an earlier command line in this process quietened
        monkeypatch.delattr(module, "print", raising=False)     # them (infra.quiet): the builtin print again
    DistributedOnPolicyRunner._printed_configs.clear()  # whatever earlier tests built in this process
    env = RewardScaledEnv(make_env(2, device="cpu", backend="mjc", seed=0), 1.0)
    for cfg in (PPOConfig(), PPOConfig(), replace(PPOConfig(), learning_rate=1e-5)):  # lr: same architecture
        DistributedOnPolicyRunner(env, cfg.train_cfg(), log_dir=None, device="cpu")
    out = capsys.readouterr().out
    assert out.count("Actor Model:") == 1 and out.count("Critic Model:") == 1
    assert out.count("Resolved observation sets") == 1
    DistributedOnPolicyRunner(env, replace(PPOConfig(), hidden_dims=[64, 64]).train_cfg(), log_dir=None, device="cpu")
    assert capsys.readouterr().out.count("Actor Model:") == 1  # another architecture is printed


def test_final_stage_best_model_is_picked_by_strict_success_for_release_variants():
    """The paper's criterion counts a log still held over the bunk; a variant that pays for the release picks its
    final-stage model by the strict criterion."""
    assert tr.final_stage_score_key("paper") == "success_rate_paper"
    assert tr.final_stage_score_key("release") == tr.final_stage_score_key("grip-release") == "success_rate_strict"


def test_runner_prints_nothing_once_library_output_is_off(capsys):
    """After a command line was parsed without ``--verbose`` (infra.quiet), building a runner prints nothing."""
    import rsl_rl.algorithms.ppo
    import rsl_rl.utils.utils

    from infra import quiet

    for module in (rsl_rl.algorithms.ppo, rsl_rl.utils.utils):
        quiet._silence_prints(module)
    DistributedOnPolicyRunner._printed_configs.clear()
    env = RewardScaledEnv(make_env(2, device="cpu", backend="mjc", seed=0), 1.0)
    DistributedOnPolicyRunner(env, PPOConfig().train_cfg(), log_dir=None, device="cpu")
    assert capsys.readouterr().out == ""
