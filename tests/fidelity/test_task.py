"""The shared task: observation layout, reward terms against hand computation, actions, success, errors."""

import math

import pytest
import torch

from fidelity.spec import DEFAULT_SPEC
from fidelity.task import (
    FAILURE_REASONS,
    OBS_DIM,
    OBSERVATION_LAYOUT,
    RELIEF_BAND_PA,
    LogLoadingTask,
    SimState,
    TaskConfig,
    TaskError,
    needs_hydraulics,
    wilson_interval,
)


def make_state(n=2, **over):
    z = lambda *s: torch.zeros(n, *s)  # noqa: E731
    fields = dict(q=z(7), qd=z(7), p_gb=z(3), H_gb=torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1), v_gb=z(3),
                  p_gl=z(3), p_gr=z(3), p_l=z(3), H_l=torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1), v_l=z(3),
                  w_l=z(3), jaw_contact=torch.zeros(n, 2, dtype=torch.bool))
    fields.update(over)
    return SimState(**fields)


def test_observation_has_53_values_in_documented_order():
    assert OBS_DIM == 53 and sum(n for _, n in OBSERVATION_LAYOUT) == 53
    task = LogLoadingTask(2, "cpu")
    q = torch.arange(7.0).repeat(2, 1)
    p_gb = torch.tensor([[1.0, 2.0, 3.0]] * 2)
    p_l = torch.tensor([[4.0, 5.0, 6.0]] * 2)
    obs = task.observation(make_state(q=q, p_gb=p_gb, p_l=p_l, H_l=torch.tensor([[-0.5, 0.5, 0.5, 0.5]] * 2)))
    assert obs.shape == (2, 53)
    start = {}
    i = 0
    for name, n in OBSERVATION_LAYOUT:
        start[name] = (i, i + n)
        i += n
    sl = lambda k: obs[0, start[k][0]:start[k][1]]  # noqa: E731
    assert torch.equal(sl("q"), torch.arange(7.0))
    assert torch.equal(sl("p_gb"), p_gb[0]) and torch.equal(sl("p_l"), p_l[0])
    assert torch.equal(sl("H_l"), torch.tensor([0.5, -0.5, -0.5, -0.5]))  # canonical: w >= 0
    tgt, unl = torch.tensor(DEFAULT_SPEC.target_point_m).float(), torch.tensor(DEFAULT_SPEC.unloading_point_m).float()
    assert torch.allclose(sl("p_tgt"), tgt) and torch.allclose(sl("p_unl"), unl)
    assert torch.allclose(sl("p_gb-p_l"), p_gb[0] - p_l[0])
    assert torch.allclose(sl("p_l-p_unl"), p_l[0] - unl) and torch.allclose(sl("p_l-p_tgt"), p_l[0] - tgt)
    assert sl("a_l").item() == 0.0


def test_reward_terms_match_hand_computation():
    cfg = TaskConfig(reward="r1r2r3", weight_b=10.0)
    task = LogLoadingTask(1, "cpu", cfg)
    tgt = DEFAULT_SPEC.target_point_m
    unl = DEFAULT_SPEC.unloading_point_m
    p_l = torch.tensor([[tgt[0] + 0.3, 0.4, tgt[2]]])  # 0.5 m from the target
    p_gb = p_l + torch.tensor([[0.0, 0.0, 1.0]])  # 1 m above the log
    v_l = torch.tensor([[0.0, 0.0, -0.5]])
    s = make_state(1, p_l=p_l, p_gb=p_gb, v_l=v_l)
    terms = task.reward_terms(s)
    d_unl2 = (tgt[0] + 0.3 - unl[0]) ** 2 + 0.4**2 + (tgt[2] - unl[2]) ** 2
    assert terms["r1"].item() == pytest.approx(1 / (1 + 1.0))
    assert terms["r2"].item() == pytest.approx(tgt[2] + 10 / (1 + d_unl2), rel=1e-5)
    x_ltgt = 1 / (1 + 0.25)
    assert terms["r3"].item() == pytest.approx(1000 * x_ltgt**2 / (0.5 + 1), rel=1e-5)
    reward, _ = task.update(s)
    assert reward.item() == pytest.approx(terms["r1"].item() + terms["r2"].item() + terms["r3"].item() - 0.1, rel=1e-5)
    d_gbtgt2 = 0.3**2 + 0.4**2 + 1.0
    assert task.a_l.item() == pytest.approx(x_ltgt * 0.5 / (1 + d_gbtgt2), rel=1e-5)


def test_curriculum_stages_select_terms():
    task = LogLoadingTask(1, "cpu", TaskConfig(reward="r1r2+r3", stage=0))
    s = make_state(1, p_l=torch.tensor([[1.0, 1.0, 1.0]]))
    r0, terms = task.update(s)
    assert r0.item() == pytest.approx(terms["r1"].item() + terms["r2"].item() - 0.1, rel=1e-6)
    task.set_stage(1)
    r1, terms = task.update(s)
    assert r1.item() == pytest.approx(sum(t.item() for t in terms.values()) - 0.1, rel=1e-6)
    assert TaskConfig(reward="r1+r2+r3").num_stages == 3 and TaskConfig(reward="r1r2r3").num_stages == 1


def test_release_variant_pays_for_a_released_log_at_rest_in_the_bunk_only():
    """A log held at the target earns as much as a released one under the paper's reward; the release variant adds
    r4 = b³·x_ltgt²/(|v| + 1) only for a released log inside the bunk."""
    tgt = torch.tensor(DEFAULT_SPEC.target_point_m).float()
    outside = torch.tensor([tgt[0].item(), 2.0, 0.2])  # on the ground beside the bunk
    p_l = torch.stack([tgt, tgt, tgt + torch.tensor([0.3, 0.0, 0.0]), outside])
    contact = torch.tensor([[True, True], [False, False], [False, False], [False, False]])
    v_l = torch.tensor([[0.0, 0, 0], [0.0, 0, 0], [0.6, 0.0, 0.8], [0.0, 0, 0]])  # world 2 still rolls (1 m/s)
    s = make_state(4, p_l=p_l, p_gb=p_l, jaw_contact=contact, v_l=v_l)
    paper = LogLoadingTask(4, "cpu", TaskConfig(reward="r1r2+r3", stage=1))
    rel = LogLoadingTask(4, "cpu", TaskConfig(reward="r1r2+r3", reward_variant="release", stage=1))
    r_paper, t_paper = paper.update(s)
    r_rel, t_rel = rel.update(s)
    assert set(t_paper) == {"r1", "r2", "r3"} and set(t_rel) == {"r1", "r2", "r3", "r4"}
    assert r_paper[0].item() == pytest.approx(r_paper[1].item())  # the paper's reward: holding = releasing
    x = 1 / (1 + 0.09)
    assert t_rel["r4"].tolist() == pytest.approx([0.0, 1000.0, 1000 * x**2 / 2.0, 0.0], rel=1e-5)
    assert (r_rel - r_paper).tolist() == pytest.approx(t_rel["r4"].tolist(), rel=1e-5)
    assert r_rel[1].item() > 1.9 * r_rel[0].item()  # released at rest pays about twice the held log
    # stage 0 (r1 + r2) of the release variant is the paper's stage 0
    rel.set_stage(0)
    paper.set_stage(0)
    assert torch.allclose(rel.update(s)[0], paper.update(s)[0])


def test_grip_release_variant_stages_and_grip_term():
    assert TaskConfig(reward="r1r2+r3", reward_variant="grip-release").active_terms == ("r1", "r2", "rg")
    assert TaskConfig(reward="r1r2+r3", reward_variant="grip-release", stage=1).active_terms == (
        "r1", "r2", "r3", "rg", "r4")
    assert TaskConfig(reward="r1+r2+r3", reward_variant="release", stage=1).active_terms == ("r1", "r2")
    assert TaskConfig(reward="r1+r2r3", reward_variant="release", stage=1).active_terms == ("r1", "r2", "r3", "r4")
    contact = torch.tensor([[True, True], [True, False], [False, False]])
    s = make_state(3, p_l=torch.tensor([[3.0, 4.0, 0.15]] * 3), jaw_contact=contact)
    task = LogLoadingTask(3, "cpu", TaskConfig(reward="r1r2+r3", reward_variant="grip-release"))
    reward, terms = task.update(s)
    assert terms["rg"].tolist() == [1.0, 0.0, 0.0]  # both jaws on the log
    assert (reward[0] - reward[1]).item() == pytest.approx(1.0, rel=1e-5)
    with pytest.raises(TaskError, match="unknown reward variant"):
        TaskConfig(reward_variant="bonus")


def test_energy_variant_subtracts_the_weighted_pump_energy_from_the_final_stage():
    """grip-release-energy = grip-release + re, re = −energy_weight_per_kj · E / 1 kJ, active with r3; a task that
    needs the energy refuses an update without it."""
    assert TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy").active_terms == ("r1", "r2", "rg")
    assert TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy", stage=1).active_terms == (
        "r1", "r2", "r3", "rg", "r4", "re")
    tgt = torch.tensor(DEFAULT_SPEC.target_point_m).float()
    s = make_state(3, p_l=tgt.repeat(3, 1), p_gb=tgt.repeat(3, 1))
    energy_j = torch.tensor([0.0, 2500.0, 40_000.0], dtype=torch.float64)  # the hydraulic env reports float64
    base = LogLoadingTask(3, "cpu", TaskConfig(reward="r1r2+r3", reward_variant="grip-release", stage=1))
    en = LogLoadingTask(3, "cpu", TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy", stage=1,
                                            energy_weight_per_kj=4.0))
    assert en.needs_energy and not base.needs_energy
    r_base, _ = base.update(s)
    r_en, terms = en.update(s, energy_j)
    assert terms["re"].dtype == torch.float32 and terms["re"].tolist() == pytest.approx([0.0, -10.0, -160.0])
    assert (r_en - r_base).tolist() == pytest.approx([0.0, -10.0, -160.0], rel=1e-5)
    en.set_stage(0)  # stage 0 has no r3, so no energy term either: the same reward as grip-release
    base.set_stage(0)
    assert torch.allclose(en.update(s, energy_j)[0], base.update(s)[0])
    en.set_stage(1)
    with pytest.raises(TaskError, match="needs the pump energy"):
        en.update(s)
    with pytest.raises(TaskError, match="energy_weight_per_kj"):
        TaskConfig(energy_weight_per_kj=-1.0)


def test_relief_variant_subtracts_the_weighted_count_of_chambers_at_relief():
    """grip-release-energy-relief = grip-release-energy + rr, rr = −relief_weight × the chambers (of 12) within
    RELIEF_BAND_PA of the spec's relief setting, active with r3; it refuses an update without the pressures."""
    assert TaskConfig(reward="r1r2+r3", reward_variant="grip-release-energy-relief", stage=1).active_terms == (
        "r1", "r2", "r3", "rg", "r4", "re", "rr")
    relief = DEFAULT_SPEC.hydraulic_supply.relief_pressure_pa
    tgt = torch.tensor(DEFAULT_SPEC.target_point_m).float()
    s = make_state(3, p_l=tgt.repeat(3, 1), p_gb=tgt.repeat(3, 1))
    p = torch.full((3, 2, 6), 5.0e6)
    p[1, 0, 1] = relief  # one chamber at the setting
    p[2, :, :3] = relief - RELIEF_BAND_PA + 1.0e3  # six just inside the band ...
    p[2, 1, 5] = relief - RELIEF_BAND_PA - 1.0e3  # ... and one just below it (float32: 2 Pa steps here)
    energy_j = torch.zeros(3)
    cfg = dict(reward="r1r2+r3", stage=1, energy_weight_per_kj=4.0)
    en = LogLoadingTask(3, "cpu", TaskConfig(reward_variant="grip-release-energy", **cfg))
    rr = LogLoadingTask(3, "cpu", TaskConfig(reward_variant="grip-release-energy-relief", relief_weight=7.0, **cfg))
    assert rr.needs_pressures and rr.needs_energy and not en.needs_pressures
    r_rr, terms = rr.update(s, energy_j, p)
    assert terms["rr"].tolist() == [0.0, -7.0, -42.0]  # -0.0 == 0.0
    assert (r_rr - en.update(s, energy_j)[0]).tolist() == pytest.approx([0.0, -7.0, -42.0], rel=1e-5)
    with pytest.raises(TaskError, match="chamber pressures"):
        rr.update(s, energy_j)
    with pytest.raises(TaskError, match="relief_weight"):
        TaskConfig(relief_weight=float("nan"))
    assert needs_hydraulics("grip-release-energy-relief") and needs_hydraulics("grip-release-energy")
    assert not needs_hydraulics("grip-release")


def test_a_l_keeps_its_running_maximum():
    task = LogLoadingTask(1, "cpu")
    tgt = torch.tensor([DEFAULT_SPEC.target_point_m]).float()
    task.update(make_state(1, p_l=tgt, p_gb=tgt))
    assert task.a_l.item() == pytest.approx(1.0)
    task.update(make_state(1, p_l=tgt + 5, p_gb=tgt + 5))
    assert task.a_l.item() == pytest.approx(1.0)


def test_action_mapping_clips_at_limits_and_mirrors_jaws():
    task = LogLoadingTask(1, "cpu")
    upper, lower = task.upper, task.lower
    goal = upper.clone()[None]
    u = task.action_to_goal(torch.ones(1, 6) * 5.0, goal, goal)  # |a| > 1 is clamped, goal stays at the limit
    assert torch.allclose(u, upper[None])
    goal = ((upper + lower) / 2)[None]
    u = task.action_to_goal(torch.tensor([[1.0, -1, 0.5, 0, 0, 1]]), goal, goal)
    step = task.speed * 0.09
    assert u[0, 0].item() == pytest.approx(goal[0, 0].item() + step[0].item(), rel=1e-5)
    assert u[0, 1].item() == pytest.approx(goal[0, 1].item() - step[1].item(), rel=1e-5)
    assert u[0, 5].item() == u[0, 6].item()  # mirrored jaws: one output drives both
    # speeds are the documented crane speeds
    assert math.degrees(task.speed[0].item()) == pytest.approx(25) and task.speed[3].item() == pytest.approx(0.5)


def test_success_criteria_and_failure_reasons():
    task = LogLoadingTask(3, "cpu")
    tgt = torch.tensor(DEFAULT_SPEC.target_point_m).float()
    p_l = torch.stack([tgt, tgt + torch.tensor([0.5, 0.3, 0.0]), torch.tensor([3.0, 4.0, 0.15])])
    contact = torch.tensor([[False, False], [True, True], [False, False]])
    p_gb = p_l + torch.tensor([[0, 0, 3.0], [0, 0, 0.0], [0, 0, 3.0]])  # world 1 still holds its log
    s = make_state(3, p_l=p_l, jaw_contact=contact, p_gb=p_gb)
    task.update(s)
    assert task.success_paper(s).tolist() == [True, True, False]  # within 0.8165 m of the target
    assert task.success_strict(s).tolist() == [True, False, False]  # released, at rest, in the bunk
    reason = [FAILURE_REASONS[i] for i in task.failure_reason(s)]
    assert reason == ["success", "not_released", "never_reached"]


def test_bad_configuration_errors():
    with pytest.raises(TaskError, match="unknown reward configuration"):
        TaskConfig(reward="r1*r2")
    with pytest.raises(TaskError, match="stages"):
        TaskConfig(reward="r1r2r3", stage=1)
    with pytest.raises(TaskError, match="num_envs must be positive"):
        LogLoadingTask(0, "cpu")


def test_reset_samples_are_within_limits_and_reach():
    task = LogLoadingTask(512, "cpu")
    gen = torch.Generator().manual_seed(0)
    q, pose = task.sample_reset(gen, torch.full((512,), 0.15), torch.zeros(512))
    lo = torch.tensor([j.lower for j in DEFAULT_SPEC.joints])
    hi = torch.tensor([j.upper for j in DEFAULT_SPEC.joints])
    active = [0, 1, 2, 3, 6, 7, 8]
    assert torch.all(q[:, active] >= lo[active]) and torch.all(q[:, active] <= hi[active])
    assert set(torch.sign(pose[:, 1]).tolist()) == {-1.0, 1.0}  # both sides of the machine
    assert torch.all(pose[:, :2].norm(dim=1) < DEFAULT_SPEC.max_reach_m - 0.5)
    assert torch.allclose(pose[:, 3:].norm(dim=1), torch.ones(512))


def test_wilson_interval():
    lo, hi = wilson_interval(966, 1024)
    assert lo < 966 / 1024 < hi and hi - lo < 0.03
    assert wilson_interval(0, 0) == (0.0, 0.0)
