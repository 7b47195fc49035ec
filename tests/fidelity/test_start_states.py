"""Restarts from recorded scripted-oracle states: exact restore, physics continues, mixture, statistics, errors."""

import json

import pytest
import torch

from fidelity.env import Randomization
from fidelity.lowfi.env import make_env
from fidelity.oracle import Oracle
from fidelity.start_states import StartStates, record_start_states
from fidelity.task import FAILURE_REASONS, TaskError


@pytest.fixture(scope="module")
def recorded():
    env = make_env(8, seed=5)
    states, info = record_start_states(env, 8, every=4, progress=False)
    return env, states, info


def test_recorded_states_cover_the_task_up_to_the_target(recorded):
    env, states, info = recorded
    assert info["episodes"] == 8 and info["oracle_success_strict"] > 0.7
    m = env.sim.mj_model
    assert states.qpos.shape == (len(states), m.nq) and states.qvel.shape == (len(states), m.nv)
    # approach and transport both present: some states before the grasp, some with the log held
    assert 0.2 < states.grasped.float().mean() < 0.9
    assert (states.step % 4 == 1).all() and states.step.max() < env.max_episode_length
    # nothing after the log reached the target: at every recorded state the log is still away from it
    task = env.task
    x = 1.0 / (1.0 + ((states.qpos[:, env.sim.index.log_qpos:env.sim.index.log_qpos + 3]
                       - task.p_tgt[:1]) ** 2).sum(-1))
    assert (x <= env.cfg.success_x_ltgt).all()
    # start heights are the log's resting height on the flat ground
    assert torch.allclose(states.start_z, torch.full_like(states.start_z, env.spec.log.radius_m + 0.005), atol=1e-4)


def test_restore_is_exact_and_the_oracle_finishes_from_restored_states(recorded):
    _, states, _ = recorded
    env = make_env(8, seed=11)
    env.use_start_states(states, 1.0)
    env.reset()
    assert env.from_start_state.all()
    q = env.sim.qpos()
    # every world sits exactly in one recorded state, with that state's goals and trackers
    err = (q[:, None, :] - states.qpos[None]).abs().amax(-1)
    which = err.argmin(1)
    assert err.min(1).values.max() < 1e-6
    assert torch.equal(env.goal, states.goal[which])
    assert torch.equal(env.task.grasped, states.grasped[which])
    assert torch.equal(env.task.start_z, states.start_z[which])
    # physics is consistent: held logs stay held on the next steps and the oracle completes the loading
    p_l = env.sim.state().p_l
    held = states.grasped[which] & (p_l[:, 2] > env.task.start_z + 0.3)  # lifted well clear of the ground
    assert held.any()
    oracle = Oracle(8, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    oracle.reset(torch.ones(8, dtype=torch.bool))
    for _ in range(5):
        env.step(oracle.act(env.sim.state()))
    s = env.sim.state()
    lifted = s.p_l[:, 2] > env.task.start_z + 0.1
    assert (lifted | ~held).all()
    for _ in range(env.max_episode_length - 5):
        env.step(oracle.act(env.sim.state()))
    assert env.last_outcome["success_strict"].float().mean() >= 0.75


def test_mixture_and_statistics_keep_to_the_paper_starts(recorded):
    _, states, _ = recorded
    env = make_env(64, seed=2)
    env.use_start_states(states, 0.5)
    env.reset()
    share = env.from_start_state.float().mean().item()
    assert 0.25 < share < 0.75  # Binomial(64, 0.5): outside this range with p < 1e-4
    # paper-reset worlds start with the log on the ground and the trackers cleared
    paper = ~env.from_start_state
    assert (~env.task.grasped[paper]).all() and (env.task.a_l[paper] == 0).all()
    # at the episode end the paper statistics count only the paper starts
    zero = torch.zeros(64, 6)
    for _ in range(env.max_episode_length - 1):
        env.step(zero)
    flags = env.from_start_state.clone()  # the last step resets the worlds and draws new flags
    log = env.step(zero)[3]["log"]
    ok = env.last_outcome["success_paper"]
    assert float(log["/success_rate_paper"]) == pytest.approx(float((ok & ~flags).sum() / (~flags).sum()))
    assert float(log["/start_state/success_rate_paper"]) == pytest.approx(float((ok & flags).sum() / flags.sum()))
    reason = env.last_outcome["reason"]
    never_reached = float(((reason == FAILURE_REASONS.index("never_reached")) & ~flags).sum() / (~flags).sum())
    assert float(log["/outcome/never_reached"]) == pytest.approx(never_reached)
    # fraction 1: no paper start ends, so no paper statistics are reported
    env.use_start_states(states, 1.0)
    env.reset()
    for _ in range(env.max_episode_length - 1):
        env.step(zero)
    log = env.step(zero)[3]["log"]
    assert "/success_rate_paper" not in log and "/start_state/success_rate_paper" in log
    env.use_start_states(None, 0.0)
    env.reset()
    assert not env.from_start_state.any()


def test_bad_start_states_are_refused(recorded, tmp_path):
    _, states, _ = recorded
    env = make_env(4, seed=0, randomization=Randomization(log_radius_scale=(0.8, 1.2)))
    with pytest.raises(TaskError, match="nominal scene"):
        env.use_start_states(states, 0.5)
    with pytest.raises(TaskError, match="nominal scene"):
        record_start_states(env, 4, progress=False)
    nominal = make_env(4, seed=0)
    with pytest.raises(TaskError, match="fraction"):
        nominal.use_start_states(states, 1.5)
    short = StartStates(**{**states.__dict__, "qpos": states.qpos[:, :-1]})
    with pytest.raises(TaskError, match="nq="):
        nominal.use_start_states(short, 0.5)
    path = tmp_path / "s.pt"
    states.save(path)
    assert torch.equal(StartStates.load(path).qpos, states.qpos)
    torch.save({"qpos": states.qpos}, tmp_path / "bad.pt")
    with pytest.raises(TaskError, match="not a start-states file"):
        StartStates.load(tmp_path / "bad.pt")
    with pytest.raises(TaskError, match="does not exist"):
        StartStates.load(tmp_path / "missing.pt")
    with pytest.raises(TaskError, match="rows"):
        StartStates(**{**states.__dict__, "a_l": states.a_l[:-1]})


def test_training_with_restarts_records_once_and_resumes(tmp_path):
    from policies import train as tr

    out = tmp_path / "run"
    argv = ["--device", "cpu", "--num-envs", "32", "--out", str(out), "--stage-iterations", "1", "1", "--chunk", "1",
            "--start-state-episodes", "32", "--start-state-fraction", "0.5", "--max-chunks", "1"]
    tr.train(tr.build_parser().parse_args(argv))
    meta = json.loads((out / "last.json").read_text())
    assert meta["start_states"]["fraction"] == 0.5 and meta["start_states"]["states"] > 100
    assert (out / "start_states_rank0.pt").exists()
    with open(out / "metrics.csv") as f:
        assert "start_state/success_rate_paper" in f.readline()
    progress = tr.train(tr.build_parser().parse_args(argv[:-2]))  # resumed: the states are read back
    assert progress["done"] and progress["iterations_done"] == 2
    meta = json.loads((out / "last.json").read_text())
    assert meta["start_states"]["loaded_from"] == "start_states_rank0.pt"
    assert meta["start_states"]["oracle_success_strict"] > 0.5  # the recording statistics are kept
    with pytest.raises(SystemExit, match="nominal scene"):
        tr.main(["--device", "cpu", "--out", str(tmp_path / "x"), "--start-state-episodes", "8", "--dr"])
