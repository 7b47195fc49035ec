"""FMU back-end: the reference circuit FMU equals the hydraulic back-end; a single-FMU mapping (the cylinder FMU on
the four cylinders, on the shared pump) agrees with it on a scripted trajectory; a bad mapping fails early. Machine
mappings (per-function FMUs): test_exudyn_fmu_machine.py."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from test_exudyn_model import LOG_AWAY, Q_HOLD

import hydraulics.fmus as fmus_pkg
from fidelity.exudyn.actuation import ActuationConfig
from fidelity.exudyn.model import ContactConfig, ExudynModelConfig
from fidelity.exudyn.sim import ExudynSimConfig, ExudynWorld
from fidelity.spec import DEFAULT_SPEC
from hydraulics.fmu import FmuActuator, FmuError
from hydraulics.fmu.circuit import FmuCircuit
from hydraulics.fmu.mixed import MixedCircuit

CYLINDER_MAPPING = pathlib.Path(fmus_pkg.__file__).resolve().parent / "hydraulic_cylinder.toml"


def _world(backend: str, contact: bool = False, hot_path: str = "compiled", **act) -> ExudynWorld:
    cfg = ExudynSimConfig(model=ExudynModelConfig(step_s=2e-3, contact=ContactConfig(enabled=contact)),
                          actuation=ActuationConfig(backend=backend, **act), hot_path=hot_path)
    return ExudynWorld(DEFAULT_SPEC, cfg)


def _scripted(w: ExudynWorld, periods: int) -> dict[str, np.ndarray]:
    """Scripted joint goals from the hold pose (slew, boom up, jib out, telescope out, jaws close); per control
    period the joint coordinates, chamber pressures and pump energy."""
    w.reset(Q_HOLD, LOG_AWAY)
    goal = Q_HOLD[[0, 1, 2, 3, 6, 7, 8]].copy()
    rows = {"q": [], "p": [], "e": []}
    for _ in range(periods):
        goal = goal + np.array([0.01, 0.02, -0.02, 0.03, 0.0, 0.03, 0.03])
        w.set_goal(goal)
        assert w.step(), w.error
        r = w.state_row()
        rows["q"].append(r["crane_q"].copy())
        rows["p"].append(r["pressure"].copy())
        rows["e"].append(float(r["pump_energy_j"]))
    return {k: np.array(v) for k, v in rows.items()}


@pytest.mark.parametrize("hot_path", ["compiled", "reference"])
def test_circuit_fmu_backend_equals_the_hydraulic_backend(hot_path):
    """No mapping: one circuit FMU for the six functions on the shared pump, with the parameters, kinematics, servo
    layer and friction/end-stop linearization of the hydraulic back-end: ~1 s of a scripted goal gives the same joint
    trajectories, pressures and pump energy bit for bit (compiled: C kinematics around the FMU's step; reference:
    the Python ones on both); a second episode replays the first."""
    out = {}
    for be in ("hydraulic", "fmu"):
        w = _world(be, contact=True, hot_path=hot_path)
        if be == "fmu":
            assert isinstance(w.act.circuit, FmuCircuit) and not w.act.fmus
            assert (w.act.compiled_step is not None) == (hot_path == "compiled")
            assert w.act.configs == _world("hydraulic").act.configs  # same end stops: the FMU gives the slopes
        out[be] = _scripted(w, 12)  # 12 control periods of 0.09 s
        if be == "fmu":
            again = _scripted(w, 12)
            for k in out[be]:
                assert np.array_equal(again[k], out[be][k]), k
        w.close()
    model, fmu = out["hydraulic"], out["fmu"]
    moved = np.abs(model["q"][-1] - Q_HOLD)
    assert moved[[1, 2, 3]].min() > 0.02 and model["e"].sum() > 0.0  # the crane did move, the pump did work
    for k in model:
        assert np.array_equal(fmu[k], model[k]), k


def test_single_fmu_mapping_drives_the_four_cylinders():
    """A single-FMU mapping (here the reference cylinder FMU's) means that FMU on every cylinder function, host-sized,
    the motors on the model: four FMU instances whose supply flow joins the shared pump; close to the model circuit on
    the scripted trajectory (within 2 % of each joint's motion, energy within 2 %)."""
    out = {}
    for be, act in (("hydraulic", {}), ("fmu", {"fmu_mapping": str(CYLINDER_MAPPING)})):
        w = _world(be, **act)
        if be == "fmu":
            assert isinstance(w.act.circuit, MixedCircuit) and sorted(w.act.fmus) == [1, 2, 3, 5]
            assert all(isinstance(a, FmuActuator) for a in w.act.fmus.values())
            assert w.act.model_circuit_beside_fmus.names == ["slew", "rotator"] and w.act.energy_available
        out[be] = _scripted(w, 12)
        w.close()
    moved = out["hydraulic"]["q"][-1] - Q_HOLD
    for j in (1, 2, 3, 7):
        err = np.abs(out["fmu"]["q"][:, j] - out["hydraulic"]["q"][:, j]).max()
        assert err <= 0.02 * abs(moved[j]) + 1e-6, (j, err, moved[j])
    assert out["fmu"]["e"].sum() == pytest.approx(out["hydraulic"]["e"].sum(), rel=0.02)


def test_bad_mapping_file_fails_before_simulation(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[fmu]\nkind = "cylinder"\n[inputs]\nvalve_command = { name = "no_such_variable" }\n'
                   'position = { name = "position_m" }\nvelocity = { name = "velocity_m_s" }\n'
                   '[outputs]\nforce = { name = "force_n" }\n')
    with pytest.raises(FmuError, match="no_such_variable"):
        _world("fmu", fmu_mapping=str(bad))
