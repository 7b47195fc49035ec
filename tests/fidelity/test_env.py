"""The batched mujoco-warp environment on the CPU (≤ 64 worlds): VecEnv contract, C-MuJoCo agreement,
masked resets, NaN handling, per-world randomization, bad input."""

import pytest
import torch
from tensordict import TensorDict

from fidelity.backend import SimError
from fidelity.env import LogLoadingEnv, Randomization
from fidelity.lowfi.env import make_env
from fidelity.task import OBS_DIM, TaskError

N = 16


@pytest.fixture(scope="module")
def env() -> LogLoadingEnv:
    return make_env(N, device="cpu", seed=0)


def test_vecenv_contract(env):
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs["policy"].shape == (N, OBS_DIM) and obs["critic"].shape == (N, OBS_DIM)
    assert env.num_actions == 6 and env.max_episode_length == 300
    out, rew, done, extras = env.step(torch.zeros(N, 6))
    assert rew.shape == (N,) and done.shape == (N,) and extras["time_outs"].shape == (N,)
    assert torch.isfinite(out["policy"]).all()
    # fresh tensors: the returned observation must not alias simulator memory (rsl-rl stores it before stepping)
    before = out["policy"].clone()
    env.step(torch.ones(N, 6) * 0.5)
    assert torch.equal(out["policy"], before)


def test_episode_times_out_and_auto_resets(env):
    env.episode_length_buf = torch.full((N,), env.max_episode_length - 1)  # assignment, as rsl-rl does
    obs, _, done, extras = env.step(torch.zeros(N, 6))
    assert done.all() and extras["time_outs"].all()
    assert "/success_rate_paper" in extras["log"] and "/outcome/never_reached" in extras["log"]
    assert (env.episode_length_buf == 0).all()
    assert obs["policy"][:, -1].eq(0).all()  # a_l restarts at 0


def test_masked_reset_leaves_other_worlds_untouched(env):
    for _ in range(3):
        env.step(torch.rand(N, 6, generator=torch.Generator().manual_seed(1)) * 2 - 1)
    qpos, qvel = env.sim.qpos(), env.sim.qvel()
    goal = env.goal.clone()
    mask = torch.zeros(N, dtype=torch.bool)
    mask[[0, 5]] = True
    env._reset_worlds(mask)
    qpos2, qvel2 = env.sim.qpos(), env.sim.qvel()
    assert torch.equal(qpos2[~mask], qpos[~mask]) and torch.equal(qvel2[~mask], qvel[~mask])
    assert torch.equal(env.goal[~mask], goal[~mask])
    assert not torch.equal(qpos2[mask], qpos[mask]) and qvel2[mask].abs().max() == 0
    assert (env.episode_length_buf[mask] == 0).all()


def test_nan_world_is_reset_and_counted(env):
    env.sim._qvel[3, 2] = float("nan")
    before = env.nan_resets
    obs, rew, done, extras = env.step(torch.zeros(N, 6))
    assert done[3] == 1 and not extras["time_outs"][3] and rew[3] == 0
    assert env.nan_resets == before + 1 and extras["log"]["/nan_resets"] >= 1
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(env.sim.qvel()).all()


def test_mjwarp_cpu_matches_c_mujoco():
    """Same reset, same actions: mujoco-warp (float32) and C MuJoCo (float64) trajectories agree."""
    warp_env, c_env = make_env(2, seed=7), make_env(2, backend="mjc", seed=7)
    assert torch.allclose(warp_env.sim.qpos(), c_env.sim.qpos(), atol=1e-5)
    gen = torch.Generator().manual_seed(3)
    for _ in range(25):
        a = torch.rand(2, 6, generator=gen) * 2 - 1
        warp_env.step(a)
        c_env.step(a)
    qw, qc = warp_env.sim.qpos(), c_env.sim.qpos()
    assert (qw[:, :9] - qc[:, :9]).abs().max() < 2e-3  # crane joints, rad / m
    assert (qw[:, 9:12] - qc[:, 9:12]).abs().max() < 5e-3  # log position, m
    sw, sc = warp_env.sim.state(), c_env.sim.state()
    assert (sw.p_gb - sc.p_gb).abs().max() < 5e-3 and (sw.v_gb - sc.v_gb).abs().max() < 2e-2


def test_per_world_log_radius_randomization():
    """Per-world log radius (batched geom_size + set_const): each log rests at its own radius above the ground."""
    env = make_env(6, seed=2, randomization=Randomization(log_radius_scale=(0.6, 1.4)))
    radius = env.params.log_radius_m
    assert radius.unique().numel() == 6
    for _ in range(15):
        env.step(torch.zeros(6, 6))
    z = env.sim.state().p_l[:, 2]
    near = (env.sim.state().p_l - env.sim.state().p_gb).norm(dim=1) > 1.5  # not touched by the grapple
    assert torch.allclose(z[near], radius[near], atol=0.01), (z, radius)
    mass = env.sim._m_fields["body_mass"][:, env.sim.index.log_body]
    assert (mass.argsort() == radius.argsort()).all()  # heavier logs for larger radii


def test_per_world_ground_height_and_terrain_cubes():
    """Elevated ground per world (static-geom pose written in place): the log rests on its own ground height;
    with terrain cubes the log lies on the ground or on top of cubes, never inside them."""
    from fidelity.lowfi.mjcf import SimOptions

    env = make_env(4, seed=5, randomization=Randomization(ground_z_m=(0.2, 1.0)))
    for _ in range(15):
        env.step(torch.zeros(4, 6))
    z, ground = env.sim.state().p_l[:, 2], env.params.ground_z_m
    assert ground.unique().numel() == 4
    assert torch.allclose(z, ground + env.params.log_radius_m, atol=0.01), (z, ground)
    env = make_env(4, seed=6, randomization=Randomization(rough_height_m=(0.2, 0.4)),
                   options=SimOptions(rough_cubes=24))
    for _ in range(20):
        env.step(torch.zeros(4, 6))
    z = env.sim.state().p_l[:, 2]
    assert torch.all(z > 0.14) and torch.all(z < 0.4 + 0.15 + 0.02)
    assert (z > 0.2).any()  # at least one log came to rest on cubes


def test_bad_input_errors():
    with pytest.raises(TaskError, match="num_envs must be positive"):
        make_env(0)
    with pytest.raises(TaskError, match="unknown backend"):
        make_env(1, backend="physx")
    with pytest.raises(SimError, match="no CUDA GPU"):
        make_env(1, device="cuda")


def test_randomization_nominal_is_per_field():
    """A 1.0 m ground (or a 0 scale) is not the nominal scene: each field is compared with its own default."""
    from fidelity.env import Randomization

    assert Randomization().is_nominal
    assert not Randomization(ground_z_m=(1.0, 1.0)).is_nominal  # was taken for a nominal "scale" of 1
    assert not Randomization(incline_deg=(1.0, 1.0)).is_nominal
    assert not Randomization(log_radius_scale=(0.0, 0.0)).is_nominal
    assert not Randomization(friction_scale=(0.6, 1.3)).is_nominal


def test_slow_actuators_rate_limit_the_servo_set_point_and_the_joint():
    """Actuator randomization (hydraulics-aware DR): with a rate scale of 0.4 the set-point moves at most 0.4 × the
    action step per control step, so under a full slew command the slew joint cannot pass 0.4 × the commanded angle
    and lags the ideal-servo env clearly; the ideal env is untouched (servo set-point = goal)."""
    n, steps = 4, 24
    fast = make_env(n, seed=3)
    slow = make_env(n, seed=3, randomization=Randomization(actuator_rate_scale=(0.4, 0.4)))
    assert torch.equal(fast.params.actuator_rate_scale, torch.ones(n, 7))
    assert torch.allclose(slow.params.actuator_rate_scale, torch.full((n, 7), 0.4))
    q0_fast, q0_slow = fast.sim.state().q[:, 0].clone(), slow.sim.state().q[:, 0].clone()
    mid = 0.5 * (fast.task.lower[0] + fast.task.upper[0])
    a_fast, a_slow = torch.zeros(n, 6), torch.zeros(n, 6)  # slew at full speed, away from the nearer joint limit
    a_fast[:, 0] = torch.where(q0_fast < mid, 1.0, -1.0)
    a_slow[:, 0] = torch.where(q0_slow < mid, 1.0, -1.0)
    step = slow.task._step_size[0].item()
    for _ in range(steps):
        prev = slow.servo_goal.clone()
        fast.step(a_fast)
        slow.step(a_slow)
        assert torch.all((slow.servo_goal - prev).abs() <= 0.4 * slow.task._step_size.abs() + 1e-6)
        assert torch.equal(fast.servo_goal, fast.goal)
    moved_fast = (fast.sim.state().q[:, 0] - q0_fast).abs()
    moved_slow = (slow.sim.state().q[:, 0] - q0_slow).abs()
    assert torch.all(moved_fast > 0.5 * steps * step), moved_fast
    assert torch.all(moved_slow <= 0.4 * steps * step + 0.01), moved_slow
    assert torch.all((moved_slow > 0.2 * steps * step) & (moved_slow < 0.75 * moved_fast)), (moved_slow, moved_fast)


def test_actuator_randomization_is_per_function_and_validated():
    gen = torch.Generator().manual_seed(0)
    from fidelity.spec import DEFAULT_SPEC

    r = Randomization(actuator_rate_scale=(0.3, 1.0), actuator_lag_s=(0.0, 0.2), nominal_fraction=0.5)
    p = r.sample(DEFAULT_SPEC, 256, torch.device("cpu"), gen, rough_cubes=0)
    assert torch.equal(p.actuator_rate_scale[:, 5], p.actuator_rate_scale[:, 6])  # both jaws: one grapple function
    assert p.actuator_rate_scale.min() >= 0.3 and p.actuator_lag_s.max() <= 0.2
    ideal = (p.actuator_rate_scale == 1).all(1) & (p.actuator_lag_s == 0).all(1)
    assert 0.35 < ideal.float().mean() < 0.65  # the nominal share keeps the ideal servo
    for bad in (dict(actuator_rate_scale=(0.0, 1.0)), dict(actuator_rate_scale=(0.5, 1.5)),
                dict(actuator_lag_s=(-0.1, 0.1)), dict(nominal_fraction=1.5)):
        with pytest.raises(TaskError):
            Randomization(**bad)
