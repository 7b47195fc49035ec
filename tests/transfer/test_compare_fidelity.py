"""benchmarks/compare_fidelity.py on 2 episodes per fidelity: the JSON has every metric for every fidelity."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("compare_fidelity", ROOT / "benchmarks" / "compare_fidelity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_compare_all_fidelities(lowfi_checkpoint, tmp_path):
    cf = _module()
    out = tmp_path / "cmp.json"
    cf.main(["--checkpoint", str(lowfi_checkpoint), "--episodes", "2", "--episode-steps", "12", "--workers", "0",
             "--json", str(out)])
    res = json.loads(out.read_text())
    fids = res["policies"]["lowfi"]["fidelities"]
    assert set(fids) == set(cf.FIDELITIES)
    for name, m in fids.items():
        for key in cf.METRICS:
            assert key in m, (name, key)
        assert m["episodes"] == 2 and m["real_time_factor"] > 0
        hyd = name in ("mjwarp-hydraulic", "exudyn-hydraulic", "exudyn-fmu")
        assert (m["peak_pressure_max_pa"] is not None) == hyd, name
        assert (m["relief_arrivals"] is not None) == hyd, name
        assert (m["grapple_path_rmse_like_m"] is not None) == (name in cf.LIKE_ACTUATION), name
    assert fids["mjwarp"]["grapple_path_rmse_m"] == 0.0
    assert fids["mjwarp-hydraulic"]["grapple_path_rmse_m"] > 0.0  # the hydraulic drives move the crane otherwise
    assert fids["mjc"]["grapple_path_rmse_m"] is not None
    like = res["policies"]["lowfi"]["like_actuation_path_rmse_m"]
    assert {k: v["reference"] for k, v in like.items()} == cf.LIKE_ACTUATION
    assert like["exudyn-ideal"]["path_rmse_m"] == fids["exudyn-ideal"]["grapple_path_rmse_like_m"]
    assert like["exudyn-hydraulic"]["pass"] == (like["exudyn-hydraulic"]["path_rmse_m"] < 0.3)
    assert out.with_suffix(".md").read_text().count("| lowfi |") == 6
    assert out.with_suffix(".png").stat().st_size > 0


def test_compare_bad_input(tmp_path):
    cf = _module()
    with pytest.raises(SystemExit, match="pass both --fmu"):
        cf.main(["--fmu", str(tmp_path / "x.fmu"), "--json", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit, match="--fmu-map .*none.toml does not exist") as exc:
        cf.main(["--fmu-map", str(tmp_path / "none.toml"), "--json", str(tmp_path / "a.json")])
    assert exc.value.code == 2
    missing = tmp_path / "machine.toml"  # the exudyn-fmu row's mapping: every FMU validated before any work
    missing.write_text('[functions.boom_lift]\nfmu = "missing.fmu"\n[functions.boom_lift.inputs]\n'
                       'valve_command = "u"\nposition = "s"\nvelocity = "v"\n[functions.boom_lift.outputs]\n'
                       'force = "F"\n')
    with pytest.raises(SystemExit, match="FMU/mapping problem: FMU file not found"):
        cf.main(["--fmu-map", str(missing), "--json", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit, match="exudyn-fmu fidelity"):
        cf.main(["--fmu-map", str(missing), "--fidelities", "mjc", "--json", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit, match="does not exist"):
        cf.main(["--checkpoint", str(tmp_path / "none.pt"), "--fidelities", "mjc", "--json", str(tmp_path / "a.json")])


def test_compare_keeps_an_existing_result_without_force(tmp_path):
    """An existing --json is refused before any simulation (no checkpoint is even read); the default goes to out/."""
    cf = _module()
    old = tmp_path / "old.json"
    old.write_text('{"kept": true}\n')
    with pytest.raises(SystemExit, match="exists; pass --force"):
        cf.main(["--checkpoint", str(tmp_path / "none.pt"), "--json", str(old)])
    assert json.loads(old.read_text()) == {"kept": True}
    with pytest.raises(SystemExit, match="does not exist"):  # with --force it gets as far as the checkpoint check
        cf.main(["--checkpoint", str(tmp_path / "none.pt"), "--json", str(old), "--force"])
    assert cf.build_parser().parse_args([]).json == ROOT / "out" / "compare_fidelity.json"


def test_relief_cell_names_the_functions_that_reach_relief_most():
    cf = _module()
    per_log = {"slew": 3.25, "boom_lift": 30.94, "jib_tilt": 7.78, "telescope": 0.0, "rotator": 1.13, "grapple": 1.22}
    assert cf._relief_cell({"relief_arrivals_per_loaded_log": per_log}) == \
        "44.3 (boom_lift 30.9, jib_tilt 7.8, grapple 1.2)"
    assert cf._relief_cell({"relief_arrivals_per_loaded_log": {"slew": 0.0, "grapple": 1.0}}) == "1.0 (grapple 1.0)"
    assert cf._relief_cell({"relief_arrivals_per_loaded_log": None}) == "–"
