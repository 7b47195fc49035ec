"""FMU back-end: agreement with the model hydraulics on a scripted trajectory; bad mapping fails early."""

from __future__ import annotations

import numpy as np
import pytest
from test_exudyn_model import LOG_AWAY, Q_HOLD

from fidelity.exudyn.actuation import ActuationConfig
from fidelity.exudyn.model import ContactConfig, ExudynModelConfig
from fidelity.exudyn.sim import ExudynSimConfig, ExudynWorld
from fidelity.spec import DEFAULT_SPEC


def _world(backend: str, **act) -> ExudynWorld:
    cfg = ExudynSimConfig(model=ExudynModelConfig(step_s=2e-3, contact=ContactConfig(enabled=False)),
                          actuation=ActuationConfig(backend=backend, **act))
    return ExudynWorld(DEFAULT_SPEC, cfg)


def test_fmu_matches_hydraulic_within_2_percent():
    out = {}
    for be in ("hydraulic", "fmu"):
        w = _world(be)
        w.reset(Q_HOLD, LOG_AWAY)
        goal = Q_HOLD[[0, 1, 2, 3, 6, 7, 8]].copy()
        traj = []
        for k in range(12):  # scripted joint goals: boom up, jib out, telescope out, jaws close
            goal = goal + np.array([0.0, 0.02, -0.02, 0.03, 0.0, 0.03, 0.03])
            w.set_goal(goal)
            assert w.step(), w.error
            traj.append(w.state_row()["crane_q"].copy())
        out[be] = np.array(traj)
        w.close()
    moved = out["hydraulic"][-1] - Q_HOLD
    for j in (1, 2, 3, 7):
        err = np.abs(out["fmu"][:, j] - out["hydraulic"][:, j]).max()
        assert err <= 0.02 * abs(moved[j]) + 1e-6, (j, err, moved[j])


def test_bad_mapping_file_fails_before_simulation(tmp_path):
    from hydraulics.fmu import FmuError

    bad = tmp_path / "bad.toml"
    bad.write_text('[fmu]\nkind = "cylinder"\n[inputs]\nvalve_command = { name = "no_such_variable" }\n'
                   'position = { name = "position_m" }\nvelocity = { name = "velocity_m_s" }\n'
                   '[outputs]\nforce = { name = "force_n" }\n')
    with pytest.raises(FmuError, match="no_such_variable"):
        _world("fmu", fmu_mapping=str(bad))
