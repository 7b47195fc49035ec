"""Machine mappings in the Exudyn crane: per-function FMUs (the vendor-style test FMUs of tests/hydraulics/vendor_fmus)
beside model functions on the one shared load-sensing pump; refusals before any simulation; an FMU failure ending
the episode as a solver failure with the FMU's message; energy "not available" (None, never NaN)."""

from __future__ import annotations

import json
import math
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from test_exudyn_model import LOG_AWAY, Q_HOLD

from fidelity.exudyn import env as exudyn_env
from fidelity.exudyn.actuation import ActuationConfig, ActuationError, check_actuation
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config, run_oracle
from fidelity.exudyn.model import ContactConfig, ExudynModelConfig
from fidelity.exudyn.sim import ExudynSimConfig, ExudynWorld
from fidelity.spec import CRANE_SUPPLY as FORWARDER_SUPPLY
from fidelity.spec import DEFAULT_SPEC
from fidelity.task import TaskConfig
from hydraulics.fmu import FmuActuator, FmuError
from transfer.evaluation import run_episodes
from transfer.report import _fmt

REPO = pathlib.Path(__file__).resolve().parents[2]
VENDOR_SRC = REPO / "tests" / "hydraulics" / "vendor_fmus"
SP = FORWARDER_SUPPLY
STANDBY_PA = SP.tank_pressure_pa + SP.margin_pressure_pa

#: the vendor motor on the rotator, sized as the model rotator (250 cm³/rev, no gear, 2.5 l/min at 20 bar), with
#: its own constant supply of 60 bar as a parameter (no supply-pressure input) and its supply flow on the shared pump
ROTATOR_MAPPING = """
[functions.rotator]
fmu = "vendor_motor.fmu"
kind = "motor"
[functions.rotator.inputs]
valve_command = { name = "cmd.current_mA", scale = 0.05 }
position = { name = "shaft.angle_rad", unit = "rad" }
velocity = { name = "shaft.speed_rpm", unit = "rpm" }
[functions.rotator.outputs]
force = { name = "shaft.torque_Nm", unit = "N.m" }
pressure_a = { name = "port_A.pressure_bar", unit = "bar" }
pressure_b = { name = "port_B.pressure_bar", unit = "bar" }
supply_flow = { name = "supply.flow_l_min", unit = "l/min" }
[functions.rotator.parameters]
displacement_m3_rad = { name = "motor.displacement_cm3_rev", value = 3.9789e-5, unit = "cm3/rev" }
gear_ratio = { name = "motor.gear_ratio", value = 1.0 }
rated_flow_m3_s = { name = "valve.nominal_flow_l_min", value = 4.1667e-5, unit = "l/min" }
rated_dp_pa = { name = "valve.nominal_dp_bar", value = 2.0e6, unit = "bar" }
viscous = { name = "motor.viscous_Nm_s_rad", value = 5.0, unit = "N.m.s/rad" }
line_volume = { name = "motor.line_volume_l", value = 1.0e-4, unit = "l" }
supply = { name = "supply.pressure_bar", value = 6.0e6, unit = "bar" }
[functions.rotator.state]
pressure_a = { name = "init.pressure_A_bar", unit = "bar" }
pressure_b = { name = "init.pressure_B_bar", unit = "bar" }
[functions.rotator.geometry]
displacement_m3_rad = 3.9789e-5
gear_ratio = 1.0
"""

#: the vendor cylinder without start-pressure parameters and without supply flow or pump power (it settles against
#: its load at each reset and supplies itself): its energy is not known
TELESCOPE_NO_ENERGY = """
[functions.telescope]
fmu = "vendor_cylinder_basic.fmu"
[functions.telescope.inputs]
valve_command = { name = "cmd.valve_percent", unit = "%" }
position = { name = "rod.position_mm", unit = "mm" }
velocity = { name = "rod.velocity_mm_s", unit = "mm/s" }
supply_pressure = { name = "port_P.pressure_bar", unit = "bar" }
[functions.telescope.outputs]
force = { name = "rod.force_kN", unit = "kN" }
pressure_a = { name = "chamber_A.pressure_bar", unit = "bar" }
pressure_b = { name = "chamber_B.pressure_bar", unit = "bar" }
[functions.telescope.parameters]
bore_m = { name = "geometry.bore_mm", value = 0.05, unit = "mm" }
rod_m = { name = "geometry.rod_mm", value = 0.032, unit = "mm" }
stroke_m = { name = "geometry.stroke_mm", value = 1.5, unit = "mm" }
rated_flow_m3_s = { name = "valve.nominal_flow_l_min", value = 9.8e-4, unit = "l/min" }
"""


@pytest.fixture(scope="module")
def vendor_dir(tmp_path_factory, vendor_builder):
    """The vendor test FMUs built with the C compiler beside copies of their mapping files (and two more)."""
    vendor = vendor_builder
    out = tmp_path_factory.mktemp("vendor_machine")
    try:
        for variant in vendor.VARIANTS:
            vendor.build(variant, out)
    except vendor.CompilerMissing as exc:
        pytest.skip(str(exc))
    for toml in VENDOR_SRC.glob("*.toml"):
        shutil.copy(toml, out)
    (out / "machine_rotator.toml").write_text(ROTATOR_MAPPING)
    (out / "machine_no_energy.toml").write_text(TELESCOPE_NO_ENERGY)
    return out


def _edited(vendor_dir: pathlib.Path, name: str, edit) -> pathlib.Path:
    path = vendor_dir / name
    path.write_text(edit((vendor_dir / "machine_boom_lift.toml").read_text()))
    return path


def _with_parameter(vendor_dir: pathlib.Path, name: str, entry: str) -> pathlib.Path:
    """machine_boom_lift.toml with one more FMU parameter (the vendor FMU's test switches)."""
    return _edited(vendor_dir, name, lambda t: t.replace("[functions.boom_lift.state]",
                                                         f"{entry}\n\n[functions.boom_lift.state]"))


def _world(backend: str, **act) -> ExudynWorld:
    cfg = ExudynSimConfig(model=ExudynModelConfig(step_s=2e-3, contact=ContactConfig(enabled=False)),
                          actuation=ActuationConfig(backend=backend, **act))
    return ExudynWorld(DEFAULT_SPEC, cfg)


def _scripted(w: ExudynWorld, periods: int, rate=(0.01, 0.02, -0.02, 0.03, 0.0, 0.03, 0.03)) -> dict[str, np.ndarray]:
    """Joint goals ramped from the hold pose at ``rate`` per control period; per period the joints, pressures and
    pump energy."""
    w.reset(Q_HOLD, LOG_AWAY)
    goal = Q_HOLD[[0, 1, 2, 3, 6, 7, 8]].copy()
    rows = {"q": [], "p": [], "e": []}
    for _ in range(periods):
        goal = goal + np.asarray(rate)
        w.set_goal(goal)
        assert w.step(), w.error
        r = w.state_row()
        rows["q"].append(r["crane_q"].copy())
        rows["p"].append(r["pressure"].copy())
        rows["e"].append(float(r["pump_energy_j"]))
    return {k: np.array(v) for k, v in rows.items()} | {"goal": goal}


def test_vendor_boom_lift_beside_model_functions_on_the_shared_pump(vendor_dir):
    """The vendor cylinder on boom_lift (the rest on the model) starts in the model's closed-valve equilibrium, lifts
    the boom, and its flow and energy are the shared pump's: per step the pump pressure is the highest demand (the
    vendor FMU's fed chamber + margin), its supply input gets it, its flow is (p_P − p_T)·Q in the energy and comes
    off the model functions' pump capacity in the next step."""
    w = _world("fmu", fmu_mapping=str(vendor_dir / "machine_boom_lift.toml"))
    act = w.act
    assert sorted(act.fmus) == [1] and act.plan.shared == ("boom_lift",) and act.energy_available
    # the vendor FMU cannot save its state (no canGetAndSetFMUstate): this world runs without the corrector
    assert not act.can_restart and not w.corrects
    assert isinstance(act.fmus[1], FmuActuator)
    assert act.model_circuit_beside_fmus.names == ["slew", "jib_tilt", "telescope", "rotator", "grapple"]
    model_world = _world("hydraulic")
    assert model_world.corrects
    w.reset(Q_HOLD, LOG_AWAY)
    model_world.reset(Q_HOLD, LOG_AWAY)
    st, fmu_out = model_world.act.actuators[1].get_state(), act.fmus[1].outputs
    assert fmu_out["pressure_a"] == pytest.approx(st.pressure_a_pa, rel=1e-9)  # same equilibrium (bar round trip)
    assert fmu_out["pressure_b"] == pytest.approx(st.pressure_b_pa, rel=1e-9)
    # reported before the first step: the FMU's outputs after its initialization, the model functions' states
    p0, model_functions = w.pressures(), [0, 2, 3, 4, 5]
    assert (p0[0, 1], p0[1, 1]) == (fmu_out["pressure_a"], fmu_out["pressure_b"])
    assert np.array_equal(p0[:, model_functions], model_world.pressures()[:, model_functions])

    # one coupling step at a time with the valves fixed: boom lift opening P→A, the model functions closed
    q = Q_HOLD.copy()
    act.valve_override = np.array([0.0, 0.4, 0.0, 0.0, 0.0, 0.0])
    goal = q[[0, 1, 2, 3, 6, 7, 8]]
    flows = []
    for _ in range(5):
        p_a_before = act.fmus[1].outputs["pressure_a"]
        out = act.step(goal, np.zeros(7), q, np.zeros(9), 2e-3)
        p_pump = act.fmus[1].supply_pressure_pa
        assert p_pump == pytest.approx(min(max(p_a_before + SP.margin_pressure_pa, STANDBY_PA),
                                           SP.relief_pressure_pa), rel=1e-12)
        flow = act.fmus[1].outputs["supply_flow"]
        assert flow > 0.0
        # closed model valves draw (almost) nothing; the pump energy is the FMU's flow at the pump pressure
        assert out.pump_power_w == pytest.approx((p_pump - SP.tank_pressure_pa) * flow, rel=1e-6)
        assert act.model_circuit_beside_fmus.core.struct.max_flow_m3_s == pytest.approx(
            SP.max_flow_m3_s - (flows[-1] if flows else 0.0), rel=1e-12)
        flows.append(flow)
    act.valve_override = None

    fmu, model = _scripted(w, 12), _scripted(model_world, 12)
    for x in (w, model_world):
        x.close()
    lift = fmu["q"][:, 1] - Q_HOLD[1]
    assert lift[-1] > 0.8 * (model["q"][-1, 1] - Q_HOLD[1]) > 0.1  # the FMU lifts the boom (uncompensated valve)
    for j in (0, 3):  # slew and telescope: the model's, on the same pump
        assert abs(fmu["q"][-1, j] - model["q"][-1, j]) <= 0.05 * abs(model["q"][-1, j] - Q_HOLD[j]) + 1e-3, j
    assert np.isfinite(fmu["e"]).all() and 0.8 < fmu["e"].sum() / model["e"].sum() < 1.2


def test_reference_cylinder_fmus_on_the_shared_pump_match_the_model_circuit():
    """reference_machine.toml: the reference cylinder FMU (the core's function on its own pump inside) on the four
    cylinders, host-sized, its pump flow on the shared pump beside the model motors: joints within 1 % of each
    one's motion and pump energy within 2 % of the model circuit over the scripted ~1 s."""
    mapping = REPO / "hydraulics" / "fmus" / "reference_machine.toml"
    w = _world("fmu", fmu_mapping=str(mapping))
    assert sorted(w.act.fmus) == [1, 2, 3, 5] and w.act.plan.shared == ("boom_lift", "jib_tilt", "telescope",
                                                                        "grapple")
    out = _scripted(w, 12)
    w.close()
    model_world = _world("hydraulic")
    model = _scripted(model_world, 12)
    model_world.close()
    moved = model["q"][-1] - Q_HOLD
    for j in (0, 1, 2, 3, 6, 7):
        err = np.abs(out["q"][:, j] - model["q"][:, j]).max()
        assert err <= 0.01 * abs(moved[j]) + 1e-4, (j, err, moved[j])
    assert out["e"].sum() == pytest.approx(model["e"].sum(), rel=0.02) and model["e"].sum() > 1e3


def test_motor_fmu_on_the_rotator(vendor_dir):
    """A vendor motor FMU (mA command, rpm speed, cm³/rev) turns the rotator: the grapple follows a 0.6 rad ramp
    within 0.05 rad (the model rotator within 0.05 rad too), with a torque and energy like the model's."""
    rate = (0.0, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0)
    w = _world("fmu", fmu_mapping=str(vendor_dir / "machine_rotator.toml"))
    assert sorted(w.act.fmus) == [4] and w.act.fmus[4].rotary and w.act.plan.shared == ("rotator",)
    fmu = _scripted(w, 12, rate)
    w.close()
    model_world = _world("hydraulic")
    model = _scripted(model_world, 12, rate)
    model_world.close()
    for r in (fmu, model):
        assert abs(r["q"][-1, 6] - r["goal"][4]) < 0.05 and r["q"][-1, 6] - Q_HOLD[6] > 0.55
    assert np.isfinite(fmu["e"]).all() and 0.5 < fmu["e"].sum() / model["e"].sum() < 2.0


def test_oracle_loads_a_log_with_the_vendor_boom_lift(vendor_dir):
    """One full oracle episode with the vendor cylinder on boom_lift: the log is loaded, no solver failure, the
    relief respected, the energy per loaded log measured (≈ 15 s on one core)."""
    res = run_oracle(1, actuators="fmu", workers=0, seed=0, progress=False,
                     fmu_mapping=str(vendor_dir / "machine_boom_lift.toml"))
    assert res["solver_failures"] == 0 and res["solver_failure_reasons"] == {}
    assert res["success_rate_paper"] == 1.0, res["failure_reasons"]
    assert res["peak_pressure_max_pa"] <= 29.0e6  # the vendor's proportional port relief opens at 280 bar
    assert 50e3 < res["hydraulic_energy_per_loaded_log_j"] < 1e6


def test_cli_oracle_with_a_machine_mapping_exits_0(vendor_dir, tmp_path):
    out = tmp_path / "oracle.json"
    cmd = [sys.executable, "-m", "fidelity.exudyn", "--oracle", "--actuators", "fmu", "--fmu-map",
           str(vendor_dir / "machine_boom_lift.toml"), "--episodes", "2", "--episode-steps", "8", "--workers", "0",
           "--json", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads(out.read_text())
    assert data["episodes"] == 2 and data["actuators"] == "fmu" and data["fmu_mapping"].endswith("boom_lift.toml")
    assert data["solver_failures"] == 0 and data["hydraulic_energy_j"] > 0.0


def test_unit_mismatch_refused_at_env_construction(vendor_dir, capsys):
    """A wrong unit is refused before any world or worker starts, naming the entry, both units and the fix."""
    bad = _edited(vendor_dir, "bad_unit.toml", lambda t: t.replace('unit = "kN"', 'unit = "N"', 1))
    message = ("functions.boom_lift.outputs.force (rod.force_kN): mapping says 'N' but the FMU declares 'kN' "
               "(factor 1000): write unit = \"kN\"")
    with pytest.raises(FmuError) as err:
        ExudynVecEnv(2, make_sim_config("fmu", fmu_mapping=str(bad)), workers=2)
    assert str(err.value) == message
    with pytest.raises(SystemExit) as exit_:
        exudyn_env.main(["--oracle", "--fmu-map", str(bad), "--episodes", "1"])
    assert exit_.value.code == 2 and capsys.readouterr().err == f"error: {message}\n"
    with pytest.raises(ActuationError, match="machine mapping, whose functions name their FMUs"):
        check_actuation(ActuationConfig(backend="fmu", fmu_mapping=str(bad), fmu_path=str(bad)))


@pytest.mark.parametrize("old,new,message", [
    ("\nbore_m = 0.08\nrod_m = 0.05", "\nbore_m = -0.08\nrod_m = 0.05",
     "functions.boom_lift.geometry.bore_m (the bore, m) must be a finite number > 0, got -0.08"),
    ('value = 0.08, unit = "mm"', 'value = -0.08, unit = "mm"',
     "functions.boom_lift.parameters.bore_m.value (the bore, m) must be a finite number > 0, got -0.08"),
], ids=["geometry-bore", "parameter-bore"])
def test_bad_geometry_refused_before_any_world(vendor_dir, capsys, old, new, message):
    """A negative bore (in [geometry] or [parameters]) is one error line, exit code 2, before any world is built."""
    bad = _edited(vendor_dir, "bad_bore.toml", lambda t: t.replace(old, new, 1))
    with pytest.raises(FmuError, match=f"^mapping {re.escape(str(bad))}: {re.escape(message)}$"):
        ExudynVecEnv(2, make_sim_config("fmu", fmu_mapping=str(bad)), workers=2)
    with pytest.raises(SystemExit) as exit_:
        exudyn_env.main(["--oracle", "--actuators", "fmu", "--fmu-map", str(bad), "--episodes", "1", "--workers", "0"])
    assert exit_.value.code == 2 and capsys.readouterr().err == f"error: mapping {bad}: {message}\n"


@pytest.mark.parametrize("switch,reason", [
    ("test.fail_at_s", r"FMU failure: boom_lift FMU 'vendor_cylinder.fmu' doStep failed at t = 0\.15 s: "
                       r"\[error\S*\] solver failure in chamber A at t = 0\.15 s \(test\.fail_at_s = 0\.15\)"),
    ("test.nan_at_s", r"FMU failure: boom_lift FMU 'vendor_cylinder.fmu' output 'force' \(rod\.force_kN\) is nan "
                      r"at t = 0\.15 s"),
])
def test_fmu_failure_ends_the_episode_as_a_solver_failure(vendor_dir, capsys, switch, reason):
    """An FMU that fails inside the loop (doStep error, NaN output) ends that world's episode as a solver failure
    with the FMU's own message (stderr, failure reasons); the env rebuilds the world and keeps stepping."""
    mapping = _with_parameter(vendor_dir, f"{switch}.toml",
                              f'switch = {{ name = "{switch}", value = 0.15, unit = "s" }}')
    env = ExudynVecEnv(2, make_sim_config("fmu", fmu_mapping=str(mapping)), workers=0,
                       task_config=TaskConfig(episode_steps=6))
    try:
        env.reset()
        failures, dones = [], []
        for _ in range(3):
            _, _, done, extras = env.step(torch.zeros(2, 6))
            failures += extras["solver_failures"]
            dones.append(done.clone())
        assert [i for i, _ in failures] == [0, 1]  # both worlds fail in the 2nd control period (0.09–0.18 s)
        for _, message in failures:
            assert re.match(reason, message), message
        assert dones[1].all() and not dones[2].any()  # the episode ended there; the rebuilt worlds run on
        assert env.sim.failure_reasons == {} and len(env.sim.failure_log) == 2
        err = capsys.readouterr().err
        assert err.count("episode ended by solver failure: FMU failure: boom_lift FMU 'vendor_cylinder.fmu'") == 2
        assert "PreStepUserFunction" not in err
    finally:
        env.close()


def test_energy_not_available_is_none_never_nan(vendor_dir):
    """A self-supplied FMU without pump power (here on the telescope, settled against its load at reset): the env's
    energy is None, the evaluation's energies are None and the report prints "not available"; states stay finite."""
    mapping = str(vendor_dir / "machine_no_energy.toml")
    plan = check_actuation(ActuationConfig(backend="fmu", fmu_mapping=mapping))
    assert plan.no_energy == ("telescope",) and plan.shared == () and not plan.energy_available
    env = ExudynVecEnv(1, make_sim_config("fmu", fmu_mapping=mapping), workers=0,
                       task_config=TaskConfig(episode_steps=4))
    try:
        assert env.sim.energy() is None
        metrics, _ = run_episodes(env, lambda obs: torch.zeros(1, 6), 1)
        state = env.sim.state()
        assert all(torch.isfinite(getattr(state, k).float()).all() for k in state._fields)
    finally:
        env.close()
    assert metrics["hydraulic_energy_j"] is None and metrics["hydraulic_energy_per_loaded_log_j"] is None
    assert metrics["peak_pressure_max_pa"] > 0 and all(not (isinstance(v, float) and math.isnan(v))
                                                       for v in metrics.values())
    assert _fmt("hydraulic_energy_per_loaded_log_j", metrics["hydraulic_energy_per_loaded_log_j"]) == "not available"
