"""The scripted oracle loads logs through the policy's action interface (fixed seeds, CPU)."""

import json

from fidelity import oracle


def test_oracle_loads_logs_on_fixed_seed_set():
    result = oracle.run_oracle(episodes=32, seed=123, device="cpu", num_envs=32, progress=False)
    assert result["episodes"] == 32
    assert result["success_rate_strict"] >= 0.8, result  # the required bar: >= 80 % strict over >= 256
    assert result["success_rate_paper"] >= result["success_rate_strict"] - 0.05
    assert sum(result["failure_reasons"].values()) == 32


def test_oracle_cli_writes_json(tmp_path):
    out = tmp_path / "o.json"
    oracle.main(["--episodes", "4", "--seed", "5", "--json", str(out)])
    data = json.loads(out.read_text())
    for key in ("episodes", "success_rate_paper", "success_rate_strict", "failure_reasons"):
        assert key in data
    assert 0.0 <= data["success_rate_strict"] <= 1.0 and data["episodes"] == 4


def test_memoryless_oracle_loads_logs():
    """The state-only variant (DAgger's expert) loads logs as well as the stateful one on a fixed seed set."""
    result = oracle.run_oracle(episodes=32, seed=123, device="cpu", num_envs=32, progress=False, memoryless=True)
    assert result["memoryless"] is True
    assert result["success_rate_strict"] >= 0.85, result
    assert result["success_rate_paper"] >= 0.8, result


def test_memoryless_phase_depends_on_the_state_only():
    """Same state, different history (phase register and timers scrambled) -> same phase and action."""
    import torch

    from fidelity.lowfi.env import make_env

    env = make_env(16, device="cpu", seed=4)
    o = oracle.Oracle(16, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    env.reset()
    o.reset(torch.ones(16, dtype=torch.bool))
    for _ in range(60):  # reach a mix of phases
        env.step(o.act(env.sim.state()))
    s = env.sim.state()
    a1, ph1 = o.act(s), o.phase.clone()
    o.phase = torch.randint(0, 8, (16,))
    o.timer = torch.rand(16) * 10
    a2 = o.act(s)
    assert torch.equal(ph1, o.phase) and torch.equal(a1, a2)
    assert len(set(ph1.tolist())) > 1  # more than one phase visited: the check is not vacuous


def test_memoryless_descent_has_state_hysteresis():
    """Over the log with the jaws open: a grapple still at the approach height (0.7 m above the log) descends only
    when tightly aligned, one already below 0.6 m keeps descending with looser tolerances (else a swinging
    hydraulic rotator flips it back to APPROACH and it bobs above the log, as measured in Exudyn)."""
    import torch

    from fidelity.lowfi.env import make_env

    env = make_env(2, device="cpu", seed=4)
    env.reset()
    o = oracle.Oracle(2, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    s = env.sim.state()
    q = s.q.clone()
    q[:, 5] = o.jaw_open  # jaws open
    s = s._replace(q=q)
    goal = o._rotator_goal(s, oracle.log_yaw(s.H_l))
    q[:, 4] = goal + 0.2  # 0.2 rad rotator error: outside the strict 0.12, inside the loose 0.35
    offset = torch.tensor([0.25, 0.0, 0.0])  # 25 cm off in xy: outside the strict 0.22 m, inside the loose 0.3 m
    p_gb = s.p_l + offset + torch.tensor([[0.0, 0.0, 0.45], [0.0, 0.0, 0.75]])  # world 0 low, world 1 high
    s = s._replace(q=q, p_gb=p_gb, v_gb=torch.zeros_like(s.v_gb))
    ph = o.infer_phase(s)
    assert ph.tolist() == [oracle.DESCEND, oracle.APPROACH]
    q[:, 4] = goal + 0.5  # too far off even for the loose test
    assert o.infer_phase(s._replace(q=q)).tolist() == [oracle.APPROACH, oracle.APPROACH]


def test_memoryless_thick_log_grip_counts_jaw_contact():
    """Jaws stopped short of full closure on a thick log still creep while the crane lifts; with both jaws touching
    the log the memoryless oracle counts it as held (was: only jaws at rest, so it fell back to CLOSE and lowered
    the grapple again — log radius +50 %, CPU, 256 episodes seed 1: 21 → 43 % paper success, nominal 256 episodes
    still 100 % strict)."""
    import torch

    from fidelity.lowfi.env import make_env

    env = make_env(3, device="cpu", seed=4)
    env.reset()
    o = oracle.Oracle(3, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    s = env.sim.state()
    q, qd = s.q.clone(), s.qd.clone()
    q[:, 5] = o.jaw_open + 0.55 * (o.jaw_closed - o.jaw_open)  # 55 % closed: stopped on a thick log
    qd[:, 5] = 0.2  # still creeping
    p_gb = s.p_l + torch.tensor([0.0, 0.0, 0.05])  # on the log axis, just above its centre
    contact = torch.tensor([[True, True], [True, False], [False, False]])
    s = s._replace(q=q, qd=qd, p_gb=p_gb, v_gb=torch.zeros_like(s.v_gb), jaw_contact=contact)
    ph = o.infer_phase(s).tolist()
    assert ph[0] in (oracle.LIFT, oracle.CARRY) and ph[1] == oracle.CLOSE and ph[2] == oracle.CLOSE
