"""Every benchmark script (benchmarks/*.py) refuses bad input before any work: one line ``error: ...`` on stderr,
exit code 2.

In-process (``main([...])``, ``SystemExit`` caught); each script's work (simulation, training, evaluation, timing
loops) is replaced by a function that fails the test, so a refusal that came too late shows up. One case runs as a
subprocess to check that no traceback reaches the terminal.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCHMARKS = ROOT / "benchmarks"
SKIPPED: set[str] = set()

#: per script: the functions (module attributes, dotted) that do its work
WORK: dict[str, tuple[str, ...]] = {
    "compare_fidelity": ("compare", "make_env"),
    "curriculum_comparison": ("run_side_by_side", "write_outputs"),
    "end_stop_drop": ("drop",),
    "energy_comparison": ("run_episodes", "ExudynVecEnv"),
    "env_throughput": ("measure",),
    "exudyn_convergence": ("run_chunk", "step_response", "chatter", "scripted_trajectory", "report"),
    "exudyn_kinematics": ("call_costs", "solver_costs"),
    "exudyn_throughput": ("build_once", "run_workers"),
    "fmu_equivalence": ("compare",),
    "generalization": ("ev.evaluate",),
    "grasp_failures": ("play",),
    "hydraulic_crosscheck": ("crosscheck",),
    "hydraulic_env_convergence": ("run_case",),
    "hydraulics_throughput": ("run_single", "run_circuit", "run_crane_actuation"),
    "ppo_throughput": ("make_training_env", "measure_env"),
    "ppo_seeds": ("run_side_by_side",),
    "sim_agreement": ("agreement",),
}
#: per script: its result-file flags and the flags that get it past the checks that come before them
OUTPUTS: dict[str, tuple[tuple[str, ...], list[str]]] = {
    "compare_fidelity": (("--json",), []),
    "curriculum_comparison": (("--json",), ["--device", "cpu"]),
    "end_stop_drop": (("--json",), []),
    "energy_comparison": (("--json",), ["--checkpoints", str(ROOT / "policies" / "checkpoints" / "dart_dr.pt"),
                                        str(ROOT / "policies" / "checkpoints" / "ppo_hydraulic.pt")]),
    "env_throughput": (("--json",), []),
    "exudyn_convergence": (("--json",), []),
    "exudyn_kinematics": (("--json",), []),
    "exudyn_throughput": (("--json",), []),
    "fmu_equivalence": (("--json",), []),
    "generalization": (("--json",), ["--device", "cpu"]),
    "grasp_failures": (("--json",), []),
    "hydraulic_crosscheck": (("--json", "--png"), []),
    "hydraulic_env_convergence": (("--json",), []),
    "hydraulics_throughput": (("--out",), []),
    "ppo_throughput": (("--json",), ["--device", "cpu"]),
    "ppo_seeds": (("--json",), ["--device", "cpu"]),
    "sim_agreement": (("--json",), []),
}
_MODULES: dict[str, ModuleType] = {}


def _module(name: str) -> ModuleType:
    if name not in _MODULES:
        spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up while it is being executed
        spec.loader.exec_module(module)
        _MODULES[name] = module
    return _MODULES[name]


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the input was checked")


def _refused(monkeypatch, capsys, name: str, argv: list[str]) -> str:
    """Run ``name``'s main on ``argv`` with its work replaced; assert exit code 2 and one ``error:`` line; return
    that line."""
    module = _module(name)
    for dotted in WORK[name]:
        owner = module
        *path, attr = dotted.split(".")
        for part in path:
            owner = getattr(owner, part)
        monkeypatch.setattr(owner, attr, _no_work)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        module.main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and err.endswith("\n"), err
    return err[:-1]


def test_every_benchmark_script_is_covered():
    scripts = {p.stem for p in BENCHMARKS.glob("*.py")} - SKIPPED
    assert scripts == set(WORK) == set(OUTPUTS)


@pytest.mark.parametrize("name", sorted(WORK))
def test_unknown_flag_is_one_line(monkeypatch, capsys, name):
    line = _refused(monkeypatch, capsys, name, ["--no-such-flag"])
    assert line == f"error: unrecognized arguments: --no-such-flag (see python benchmarks/{name}.py --help)"


@pytest.mark.parametrize("name,flag", [(n, f) for n in sorted(OUTPUTS) for f in OUTPUTS[n][0]])
def test_unwritable_output_refused_before_any_work(monkeypatch, capsys, tmp_path, name, flag):
    """A result file under a plain file cannot be written: refused before the work, not found after it."""
    plain = tmp_path / "plain.txt"
    plain.write_text("a file, not a folder")
    bad = plain / "result.json"
    line = _refused(monkeypatch, capsys, name, [*OUTPUTS[name][1], flag, str(bad)])
    assert line == f"error: {flag} {bad}: {plain} is a file, not a folder"


@pytest.mark.parametrize("name,argv,message", [
    ("compare_fidelity", ["--num-envs", "0"], "argument --num-envs: must be a positive integer, got '0'"),
    ("compare_fidelity", ["--num-envs", "-1"], "argument --num-envs: must be a positive integer, got '-1'"),
    ("compare_fidelity", ["--episode-steps", "-5"], "argument --episode-steps: must be a positive integer, got '-5'"),
    ("compare_fidelity", ["--episodes", "2.5"], "argument --episodes: expected an integer, got '2.5'"),
    ("compare_fidelity", ["--workers", "-1"], "argument --workers: must be an integer >= 0, got '-1'"),
    ("compare_fidelity", ["--seeds", "0", "0"], "--seeds repeats a value: 0 0"),
    ("compare_fidelity", ["--device", "tpu"], "argument --device: invalid choice: 'tpu'"),
    ("generalization", ["--device", "cpu", "--only", "nomnal"],
     "--only: unknown scenario 'nomnal' (known: 'nominal', 'log radius -50 %', "),
    ("generalization", ["--device", "cpu", "--episodes", "0"],
     "argument --episodes: must be a positive integer, got '0'"),
    ("generalization", ["--device", "cpu", "--checkpoint", "none.pt"], "none.pt"),
    ("curriculum_comparison", ["--device", "cpu", "--configs", "r9"],
     "unknown reward configuration 'r9' (known: r1+r2+r3, "),
    ("curriculum_comparison", ["--device", "cpu", "--w", "nan"], "argument --w: must be a finite number, got 'nan'"),
    ("curriculum_comparison", ["--device", "cpu", "--start-state-fraction", "0"],
     "argument --start-state-fraction: must lie in (0, 1], got '0'"),
    ("curriculum_comparison", ["--merge", "missing.json"], "--merge missing.json: cannot read a result file"),
    ("curriculum_comparison", ["--device", "cpu", "--refresh-from-runs"],
     "--refresh-from-runs recomputes the rows of --merge files: pass --merge JSON ..."),
    ("env_throughput", ["--worlds", "16", "0"], "argument --worlds: must be a positive integer, got '0'"),
    ("env_throughput", ["--seconds", "inf"], "argument --seconds: must be a finite number, got 'inf'"),
    ("env_throughput", ["--profile"], "--profile times kernels on the GPU: it needs --device cuda"),
    ("env_throughput", ["--actuators", "pneumatic"], "argument --actuators: invalid choice: 'pneumatic'"),
    ("exudyn_convergence", ["--step-command", "1.5"], "argument --step-command: must lie in [-1, 1], got '1.5'"),
    ("exudyn_convergence", ["--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
    ("exudyn_convergence", ["--parts-only", "--report-only"],
     "--parts-only and --report-only exclude each other: pass one of them"),
    ("fmu_equivalence", ["--episode-steps", "1"], "--episode-steps must be at least 2, got 1"),
    ("fmu_equivalence", ["--workers", "-2"], "argument --workers: must be an integer >= 0, got '-2'"),
    ("fmu_equivalence", ["--fmu-map", "none.toml"], "--fmu-map none.toml does not exist"),
    ("grasp_failures", ["--num-envs", "-1"], "argument --num-envs: must be a positive integer, got '-1'"),
    ("grasp_failures", ["--backends", "ideal", "ideal"], "--backends repeats a value: ideal ideal"),
    ("grasp_failures", ["--pinch-gap-rad", "-0.1"], "argument --pinch-gap-rad: must be a positive number, got '-0.1'"),
    ("hydraulic_crosscheck", ["--h-ms", "0"], "argument --h-ms: must be a positive number, got '0'"),
    ("hydraulic_crosscheck", ["--h-ms", "0.3"], "--h-ms must divide 1 ms, got 0.3"),
    ("hydraulics_throughput", ["--dt", "0"], "argument --dt: must be a positive number, got '0'"),
    ("hydraulics_throughput", ["--repeats", "0"], "argument --repeats: must be a positive integer, got '0'"),
    ("ppo_throughput", ["--device", "cpu", "--num-envs", "32", "0"],
     "argument --num-envs: must be a positive integer, got '0'"),
    ("ppo_throughput", ["--device", "cpu", "--warmup-iterations", "-1"],
     "argument --warmup-iterations: must be an integer >= 0, got '-1'"),
    ("ppo_throughput", ["--device", "cpu", "--variants", "rsl", "rsl"], "--variants repeats a value: rsl rsl"),
    ("sim_agreement", ["--duration-s", "0.05"], "--duration-s must be at least one control period (0.09 s), got 0.05"),
    ("sim_agreement", ["--exudyn-fine-step-ms", "0.7"], "--exudyn-fine-step-ms 0.0007 s does not divide the control"),
    ("sim_agreement", ["--mjwarp-fine-case", "0:20:0.125"],
     "argument --mjwarp-fine-case: expected MECH:CIRCUIT:SUB_MS (e.g. 12:20:0.125) or none, got '0:20:0.125' "
     "(mechanics_substeps must be an integer >= 1, got 0)"),
    ("sim_agreement", ["--oracle-episodes", "-1"], "argument --oracle-episodes: must be an integer >= 0, got '-1'"),
])
def test_bad_flag_refused_before_any_work(monkeypatch, capsys, tmp_path, name, argv, message):
    monkeypatch.chdir(tmp_path)  # relative paths of the cases resolve here; defaults stay where they are
    assert message in _refused(monkeypatch, capsys, name, argv)


def test_end_stop_drop_creates_the_json_folder(tmp_path):
    """A --json in a folder that does not exist yet: the check lets it pass, so the write creates the folder."""
    out = tmp_path / "new" / "drop.json"
    _module("end_stop_drop").main(["--masses-kg", "300", "--steps-s", "5e-3", "--duration-s", "0.05", "--json",
                                   str(out)])
    assert '"results"' in out.read_text() and [p.name for p in out.parent.iterdir()] == ["drop.json"]


def test_no_traceback_from_the_command_line(tmp_path):
    res = subprocess.run([sys.executable, str(BENCHMARKS / "compare_fidelity.py"), "--num-envs", "-1", "--json",
                          str(tmp_path / "x.json")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 2
    assert res.stderr == ("error: argument --num-envs: must be a positive integer, got '-1' "
                          "(see python benchmarks/compare_fidelity.py --help)\n")
    assert not (tmp_path / "x.json").exists()
