"""Every command-line entry point refuses bad input before any work: one line ``error: ...`` on stderr, exit code 2.

Table test, in-process (``main([...])``, ``SystemExit`` caught); the work each CLI would start (env, Exudyn worlds,
oracle runs, evaluation) is replaced by a function that fails the test, so a refusal that came too late shows up.
One case runs as a subprocess to check that no traceback reaches the terminal.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import fidelity.exudyn.env as exudyn_env
import fidelity.oracle as oracle
from fidelity.lowfi import mjcf
from policies import evaluate, export, pretrain, select, train
from transfer import finetune

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = evaluate.SHIPPED

MAINS = {"train": train.main, "evaluate": evaluate.main, "pretrain": pretrain.main, "select": select.main,
         "export": export.main, "finetune": finetune.main, "oracle": oracle.main, "exudyn": exudyn_env.main,
         "mjcf": mjcf.main}


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the input was checked")


@pytest.fixture(autouse=True)
def no_work(monkeypatch):
    for module, name in ((train, "make_training_env"), (evaluate, "make_env"), (pretrain, "make_training_env"),
                         (export, "make_env"), (select.ev, "evaluate"), (finetune, "make_exudyn_env"),
                         (oracle, "run_oracle"), (exudyn_env, "run_oracle"), (mjcf, "build_mjcf")):
        monkeypatch.setattr(module, name, _no_work)


class _RunsCode:
    """Pickles as a call of ``os.system``: what a malicious checkpoint would hold."""

    def __reduce__(self):
        return os.system, ("echo this ran",)


def _with_actor_or_critic(tmp: Path, name: str, net: str, layer: int, shape: tuple[int, int]) -> Path:
    data = torch.load(SHIPPED, weights_only=True)
    sd = data[f"{net}_state_dict"]
    keys = [k for k, v in sd.items() if k.endswith("weight") and v.ndim == 2]
    sd[keys[layer]] = torch.zeros(shape)
    path = tmp / name
    torch.save(data, path)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    tmp = tmp_path_factory.mktemp("cli")
    (tmp / "plain.txt").write_text("a file, not a folder")
    (tmp / "garbage.pt").write_bytes(b"not a checkpoint")
    data = SHIPPED.read_bytes()
    (tmp / "truncated.pt").write_bytes(data[: len(data) // 2])
    hidden = tmp / "hidden.pt"  # weights of the shipped network, metadata of another one
    hidden.write_bytes(data)
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    meta["ppo"]["hidden_dims"] = [64, 64]
    hidden.with_suffix(".json").write_text(json.dumps(meta))
    nan = torch.load(SHIPPED, weights_only=True)  # a diverged policy: one NaN weight
    nan["actor_state_dict"]["mlp.2.weight"][3, 5] = float("nan")
    torch.save(nan, tmp / "nan.pt")
    torch.save({"actor_state_dict": _RunsCode()}, tmp / "runs_code.pt")  # a pickle that calls os.system on loading
    damaged_meta = tmp / "damaged_meta.pt"
    damaged_meta.write_bytes(data)
    damaged_meta.with_suffix(".json").write_text('{"obs_dim": 5')
    run = tmp / "ft_damaged"  # a fine-tuning run whose progress.json was cut short
    run.mkdir()
    (run / "progress.json").write_text('{"config": {"seed": 0}, "pha')
    other = tmp / "ft_other"  # a paused fine-tuning run of another seed
    other.mkdir()
    cfg = finetune._config(finetune.build_parser().parse_args(_fill(FT_OTHER, {"ckpt": str(SHIPPED),
                                                                              "ft_other": str(other)})))
    (other / "progress.json").write_text(json.dumps({"config": {**cfg, "seed": 5}, "phase": "finetune",
                                                     "iterations_done": 1, "done": False, "wall_time_s": {}}))
    return {
        "tmp": str(tmp), "ft_other": str(other), "file": str(tmp / "plain.txt"), "ckpt": str(SHIPPED),
        "garbage": str(tmp / "garbage.pt"),
        "truncated": str(tmp / "truncated.pt"), "hidden": str(hidden), "damaged_meta": str(damaged_meta),
        "ft_damaged": str(run), "nan": str(tmp / "nan.pt"), "runs_code": str(tmp / "runs_code.pt"),
        "critic_in": str(_with_actor_or_critic(tmp, "critic_in.pt", "critic", 0, (256, 40))),
        "critic_out": str(_with_actor_or_critic(tmp, "critic_out.pt", "critic", -1, (3, 128))),
        "actor_out": str(_with_actor_or_critic(tmp, "actor_out.pt", "actor", -1, (4, 128))),
    }


T = ["--device", "cpu", "--out", "{tmp}/train"]
FT_OTHER = ["--checkpoint", "{ckpt}", "--out", "{ft_other}", "--workers", "0", "--num-envs", "2"]
FT = ["--checkpoint", "{ckpt}", "--out", "{tmp}/ft", "--workers", "0", "--num-envs", "2"]
CASES = [
    # policies.train
    ("train", [*T, "--chunk", "0"], "argument --chunk: must be a positive integer, got '0'"),
    ("train", [*T, "--stage-iterations", "0", "-3"], "argument --stage-iterations: must be a positive integer"),
    ("train", [*T, "--num-envs", "-4"], "argument --num-envs: must be a positive integer, got '-4'"),
    ("train", [*T, "--w", "nan"], "argument --w: must be a finite number"),
    ("train", [*T, "--lr", "inf"], "argument --lr: must be a finite number"),
    ("train", [*T, "--reward", "r9"], "argument --reward: invalid choice"),
    ("train", [*T, "--start-state-fraction", "0"], "must lie in (0, 1]"),
    ("train", [*T, "--stage-iterations", "1", "2", "3"], "needs 1 or 2 values"),
    ("train", [*T, "--init-std", "0.1"], "--init-std needs a warm start"),
    ("train", ["--device", "cuda", "--out", "{tmp}/train"], "--device cuda: no CUDA GPU"),
    ("train", ["--device", "cpu", "--out", "{file}/run"], "--out {file}/run cannot be created: {file} is a file"),
    ("train", ["--device", "cpu", "--out", "{file}"], "--out {file} is a file, not a folder"),
    ("train", [*T, "--init-from", "{garbage}"], "cannot be read (no torch zip archive)"),
    ("train", [*T, "--init-from", "{truncated}"], "cannot be read (truncated or damaged zip archive)"),
    ("train", [*T, "--init-from", "{critic_in}"], "the critic expects 40 observations, this task has 53"),
    ("train", [*T, "--bogus"], "unrecognized arguments: --bogus"),
    # policies.evaluate
    ("evaluate", ["--num-envs", "0"], "argument --num-envs: must be a positive integer, got '0'"),
    ("evaluate", ["--episodes", "0"], "argument --episodes: must be a positive integer"),
    ("evaluate", ["--log-radius-scale", "nan"], "argument --log-radius-scale: must be a finite number"),
    ("evaluate", ["--incline-deg", "45"], "incline_deg=45.0 is outside the supported range [0, 30]"),
    ("evaluate", ["--device", "cuda"], "--device cuda: no CUDA GPU"),
    ("evaluate", ["--json", "{file}/eval.json"], "--json {file}/eval.json: {file} is a file"),
    ("evaluate", ["--json", "{tmp}"], "is a folder, not a file"),
    ("evaluate", ["--checkpoint", "{tmp}/missing.pt"], "does not exist"),
    ("evaluate", ["--checkpoint", "{garbage}"], "damaged, truncated or not written by torch.save"),
    ("evaluate", ["--checkpoint", "{critic_in}"], "the critic expects 40 observations"),
    ("evaluate", ["--checkpoint", "{critic_out}"], "the critic outputs 3 values, this task needs 1"),
    ("evaluate", ["--checkpoint", "{actor_out}"], "the actor outputs 4 actions, this task needs 6"),
    ("evaluate", ["--checkpoint", "{hidden}"], "its metadata (ppo.hidden_dims) says [64, 64]"),
    ("evaluate", ["--checkpoint", "{damaged_meta}"], "is not readable JSON"),
    ("evaluate", ["--checkpoint", "{nan}"],
     "the actor's tensor mlp.2.weight holds NaN values (1 of 65536 not finite); it is not a usable policy"),
    ("evaluate", ["--checkpoint", "{runs_code}"], "holds Python objects other than tensors (posix.system), which safe "
     "loading refuses: loading it could run code, so it is not loaded"),
    # policies.pretrain, policies.select, policies.export
    ("pretrain", ["--device", "cpu", "--out", "{tmp}/bc", "--episodes", "0"], "must be a positive integer"),
    ("pretrain", ["--device", "cpu", "--out", "{tmp}/bc", "--beta0", "1.5"], "must lie in [0, 1]"),
    ("pretrain", ["--device", "cuda", "--out", "{tmp}/bc"], "no CUDA GPU"),
    ("pretrain", ["--device", "cpu", "--out", "{file}/bc"], "{file} is a file"),
    ("pretrain", ["--device", "cpu", "--out", "{tmp}/bc", "--dr-max-incline-deg", "5"], "needs --dr"),
    ("select", ["--run", "{tmp}/no_run"], "is not a policies.train run"),
    ("select", ["--run", "{tmp}", "--top", "0"], "argument --top: must be a positive integer"),
    ("export", ["--checkpoint", "{garbage}", "--out", "{tmp}/export"], "cannot be read"),
    ("export", ["--checkpoint", "{ckpt}", "--out", "{file}/export"], "{file} is a file"),
    # transfer.finetune
    ("finetune", [*FT, "--lr", "nan"], "argument --lr: must be a finite number"),
    ("finetune", [*FT, "--num-envs", "0"], "argument --num-envs: must be a positive integer"),
    ("finetune", [*FT, "--workers", "-1"], "argument --workers: must be an integer >= 0"),
    ("finetune", [*FT, "--dagger-lr", "0"], "argument --dagger-lr: must lie in (0, 1]"),
    ("finetune", ["--checkpoint", "{ckpt}", "--out", "{file}/ft"], "{file} is a file"),
    ("finetune", ["--checkpoint", "{critic_in}", "--out", "{tmp}/ft"], "the critic expects 40 observations"),
    ("finetune", ["--checkpoint", "{nan}", "--out", "{tmp}/ft"], "tensor mlp.2.weight holds NaN values"),
    ("finetune", ["--checkpoint", "{ckpt}", "--out", "{ft_damaged}", "--workers", "0", "--num-envs", "2"],
     "progress.json is damaged (JSONDecodeError); pass --force"),
    ("finetune", FT_OTHER, "holds a run with other settings (seed: 5 -> 0); pass --force"),
    # fidelity.oracle, python -m fidelity.exudyn, fidelity.lowfi.mjcf
    ("oracle", ["--log-radius-scale", "nan"], "argument --log-radius-scale: must be a finite number"),
    ("oracle", ["--episodes", "0"], "argument --episodes: must be a positive integer"),
    ("oracle", ["--num-envs", "-2"], "argument --num-envs: must be a positive integer"),
    ("oracle", ["--device", "cuda"], "no CUDA GPU"),
    ("oracle", ["--backend", "mjc", "--device", "cuda"], "--backend mjc runs on the CPU only"),
    ("oracle", ["--json", "{file}/o.json"], "{file} is a file"),
    ("exudyn", ["--oracle", "--num-envs", "0"], "argument --num-envs: must be a positive integer, got '0'"),
    ("exudyn", ["--oracle", "--num-envs", "-1"], "argument --num-envs: must be a positive integer"),
    ("exudyn", ["--oracle", "--episodes", "0"], "argument --episodes: must be a positive integer"),
    ("exudyn", ["--oracle", "--workers", "-1"], "argument --workers: must be an integer >= 0"),
    ("exudyn", ["--oracle", "--episode-steps", "0"], "argument --episode-steps: must be a positive integer"),
    ("exudyn", ["--oracle", "--json", "{file}/x.json"], "{file} is a file"),
    ("exudyn", ["--oracle", "--replay", "{file}/x.npz"], "--replay {file}/x.npz"),
    ("exudyn", [], "nothing to do: pass --oracle"),
    ("mjcf", ["--rough-cubes", "-1"], "argument --rough-cubes: must be an integer >= 0"),
    ("mjcf", ["--out", "{file}/f.xml"], "{file} is a file"),
]


def _fill(items: list[str], files: dict[str, str]) -> list[str]:
    return [x.format(**files) for x in items]


@pytest.mark.parametrize("cli,argv,phrase", CASES, ids=[f"{c}:{' '.join(a)}"[:60] for c, a, _ in CASES])
def test_bad_input_is_refused_with_one_line_and_exit_code_2(cli, argv, phrase, files, capsys):
    with pytest.raises(SystemExit) as exc:
        MAINS[cli](_fill(argv, files))
    assert exc.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), captured.err
    assert phrase.format(**files) in err[0]
    assert "weights_only" not in err[0] and "Traceback" not in captured.err


def test_exit_code_2_and_no_traceback_from_the_shell():
    """The same refusal through ``python -m`` (what a user types): one stderr line, no traceback."""
    r = subprocess.run([sys.executable, "-m", "fidelity.exudyn", "--oracle", "--num-envs", "0"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == ["error: argument --num-envs: must be a positive integer, got '0' "
                                     "(see python -m fidelity.exudyn --help)"]
