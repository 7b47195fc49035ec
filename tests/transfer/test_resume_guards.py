"""transfer.finetune resumes only the run it started: other settings (every flag but the run-only ones) or another
content behind ``--checkpoint`` are refused, naming what differs; a second process on the same ``--out`` is refused
while the first holds it; damaged DAgger resume files fall back to the newest intact state and the run still ends
identical to an uninterrupted one; Ctrl-C and a full disk end the command in one line.

Runs on 2 hydraulic Exudyn worlds in this process, 20-step episodes (the settings of test_finetune.py).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from infra import cli, files
from transfer import finetune as ft
from transfer.dagger import PREVIOUS

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--num-envs", "2", "--workers", "0", "--episodes", "2", "--episode-steps", "20", "--no-progress",
         "--no-video", "--lowfi-backend", "mjc"]
PPO = [*SMALL, "--method", "ppo", "--iterations", "2", "--chunk", "1", "--num-steps-per-env", "8"]
DAGGER = [*SMALL, "--method", "dagger", "--dagger-rounds", "2", "--dagger-episodes", "2", "--anchor-episodes", "2",
          "--dagger-epochs", "2"]


def _argv(ckpt: Path, out: Path, flags: list[str], *extra: str) -> list[str]:
    return ["--checkpoint", str(ckpt), "--out", str(out), *flags, *extra]


def _run(ckpt: Path, out: Path, flags: list[str], *extra: str) -> dict:
    return ft.run(ft.build_parser().parse_args(_argv(ckpt, out, flags, *extra)))


def _refused(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        ft.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.fixture(scope="module")
def own_checkpoint(lowfi_checkpoint, tmp_path_factory) -> Path:
    """A copy of the low-fi checkpoint (and its metadata) that the tests may replace."""
    path = tmp_path_factory.mktemp("ckpt") / "policy.pt"
    shutil.copy(lowfi_checkpoint, path)
    shutil.copy(lowfi_checkpoint.with_suffix(".json"), path.with_suffix(".json"))
    return path


@pytest.fixture(scope="module")
def paused_ppo(own_checkpoint, tmp_path_factory) -> Path:
    """A PPO fine-tune paused after its first chunk."""
    out = tmp_path_factory.mktemp("paused") / "ppo"
    assert _run(own_checkpoint, out, PPO, "--max-chunks", "1")["iterations_done"] == 1
    return out


@pytest.fixture
def ppo_run(paused_ppo, tmp_path) -> Path:
    out = tmp_path / "ppo"
    shutil.copytree(paused_ppo, out)
    return out


# ------------------------------------------------------------------------------------------- other settings
def test_every_flag_that_changes_the_result_is_stored_with_the_run():
    keys = set(ft.CONFIG_KEYS)
    assert {"adapt_actor_normalizer", "lowfi_backend", "no_video", "init_std", "method", "checkpoint"} <= keys
    assert keys.isdisjoint(ft.RUN_ONLY_FLAGS)
    # the machine file is stored as the forwarder it describes (name + content hash), not as its path
    assert "forwarder" in keys and "machine" not in keys
    flags = set(vars(ft.build_parser().parse_args([])))
    assert (keys - {"forwarder"}) | {"machine"} | ft.RUN_ONLY_FLAGS == flags  # nothing listed twice or missed


def test_resume_with_the_adapt_flag_is_refused_naming_it(own_checkpoint, ppo_run, capsys):
    before = _snapshot(ppo_run)
    line = _refused(_argv(own_checkpoint, ppo_run, PPO, "--adapt-actor-normalizer"), capsys)
    assert "holds a run with other settings (adapt_actor_normalizer: False -> True)" in line and "--force" in line
    assert _snapshot(ppo_run) == before  # nothing touched


def test_a_run_stored_before_a_setting_existed_takes_its_default(own_checkpoint, ppo_run, capsys):
    progress = json.loads((ppo_run / "progress.json").read_text())
    del progress["config"]["adapt_actor_normalizer"]
    (ppo_run / "progress.json").write_text(json.dumps(progress))
    assert "adapt_actor_normalizer: False -> True" in _refused(
        _argv(own_checkpoint, ppo_run, PPO, "--adapt-actor-normalizer"), capsys)
    assert _run(own_checkpoint, ppo_run, PPO, "--max-chunks", "1")["iterations_done"] == 2  # the defaults resume


def test_a_replaced_checkpoint_is_refused(own_checkpoint, ppo_run, tmp_path, capsys):
    replaced = tmp_path / "policy.pt"  # the same path name, other weights
    shutil.copy(own_checkpoint.with_suffix(".json"), replaced.with_suffix(".json"))
    data = torch.load(own_checkpoint, weights_only=True)
    data["actor_state_dict"]["mlp.0.bias"] += 0.01
    torch.save(data, replaced)
    progress = json.loads((ppo_run / "progress.json").read_text())
    progress["config"]["checkpoint"] = str(replaced)  # the run started from this path
    (ppo_run / "progress.json").write_text(json.dumps(progress))
    before = _snapshot(ppo_run)
    line = _refused(_argv(replaced, ppo_run, PPO), capsys)
    assert line.startswith(f"error: --checkpoint {replaced}: its content changed since the run started (sha256 ")
    assert "pass the file the run started from, use another --out, or pass --force" in line
    assert _snapshot(ppo_run) == before

    shutil.copy(own_checkpoint, replaced)  # the weights back, another metadata sidecar
    meta = json.loads(replaced.with_suffix(".json").read_text())
    replaced.with_suffix(".json").write_text(json.dumps({**meta, "w": 3.0}))
    assert "its metadata sidecar changed since the run started" in _refused(_argv(replaced, ppo_run, PPO), capsys)


# ------------------------------------------------------------------------------------------- one run per --out
def test_a_second_process_on_the_same_out_is_refused_while_the_first_runs(own_checkpoint, tmp_path, monkeypatch,
                                                                          capsys):
    out = tmp_path / "ft"
    seen = {}

    def second_process(args, task, checkpoint, name):  # the zero-shot phase of the first run starts another run
        r = subprocess.run([sys.executable, "-m", "transfer.finetune", *_argv(own_checkpoint, out, PPO)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
        seen.update(code=r.returncode, err=r.stderr)
        raise KeyboardInterrupt  # and the first run is stopped

    monkeypatch.setattr(ft, "evaluate_phase", second_process)
    with pytest.raises(SystemExit) as exc:
        ft.main(_argv(own_checkpoint, out, PPO))
    assert seen["code"] == 2
    assert seen["err"].splitlines() == [f"error: --out {out} is in use by another run (pid {os.getpid()}); wait for "
                                        "it to end or use another --out"]
    assert exc.value.code == 130
    assert capsys.readouterr().err.strip().splitlines() == ["interrupted; rerun the same command to resume"]
    assert not (out / cli.LOCK_NAME).exists()  # released: the same command now continues
    assert json.loads((out / "progress.json").read_text())["phase"] == "before"


# ------------------------------------------------------------------------------------------- a full disk
def test_disk_full_at_a_checkpoint_ends_in_one_line_and_keeps_the_progress(own_checkpoint, ppo_run, monkeypatch,
                                                                           capsys):
    def short_write(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"PK\x03\x04 partial")
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 4544 vs 4450")

    previous = (ppo_run / "last.pt").read_bytes()
    monkeypatch.setattr(torch, "save", short_write)  # rsl-rl's chunk checkpoint inside learn() is the first save
    monkeypatch.setattr(files, "free_bytes", lambda folder: 0)
    with pytest.raises(SystemExit) as exc:
        ft.main(_argv(own_checkpoint, ppo_run, PPO))
    assert exc.value.code == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: disk full: cannot write {ppo_run / 'model_1.pt'} (No space left on device; 0 bytes free after the "
        "failed write); free some space and rerun the same command to resume"]
    assert (ppo_run / "last.pt").read_bytes() == previous  # the previous checkpoint and progress stay
    assert json.loads((ppo_run / "progress.json").read_text())["iterations_done"] == 1


# ------------------------------------------------------------------------------------------- damaged DAgger files
@pytest.fixture(scope="module")
def dagger_reference(own_checkpoint, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dagger") / "uninterrupted"
    assert _run(own_checkpoint, out, DAGGER)["done"]
    return out


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _same_policy(a: Path, b: Path) -> None:
    sa, sb = (torch.load(d / "finetuned.pt", weights_only=True)["actor_state_dict"] for d in (a, b))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    ra, rb = (json.loads((d / "report.json").read_text()) for d in (a, b))
    for key in ("success_rate_paper", "success_rate_strict", "failure_reasons", "hydraulic_energy_j"):
        assert ra["after"][key] == rb["after"][key], key


def test_damaged_dagger_checkpoint_falls_back_to_the_previous_round(own_checkpoint, dagger_reference, tmp_path,
                                                                     capsys):
    out = tmp_path / "dg"
    assert _run(own_checkpoint, out, DAGGER, "--max-chunks", "2")["iterations_done"] == 2
    _truncate(out / "last.pt")
    capsys.readouterr()
    final = _run(own_checkpoint, out, DAGGER)
    printed = capsys.readouterr().out
    assert "resume: skipping last.pt: checkpoint" in printed and "truncated" in printed
    assert f"resume: falling back to {PREVIOUS} (DAgger round 1; the run had reached round 2)" in printed
    assert final["done"] and [r["round"] for r in final["dagger_rounds"]] == [0, 1, 2]
    _same_policy(dagger_reference, out)


def test_damaged_dagger_data_falls_back_to_round_0_and_keeps_the_zero_shot_phase(own_checkpoint, dagger_reference,
                                                                                 tmp_path, capsys):
    out = tmp_path / "dg"
    first = _run(own_checkpoint, out, DAGGER, "--max-chunks", "1")
    _truncate(out / "dagger_data.pt")
    capsys.readouterr()
    final = _run(own_checkpoint, out, DAGGER)
    printed = capsys.readouterr().out
    assert "resume: skipping dagger_data.pt: DAgger data" in printed
    assert ("resume: falling back to the low-fi checkpoint (DAgger round 0 with the anchor demonstrations collected "
            "again; the run had reached round 1)") in printed
    assert final["done"] and final["before"] == first["before"]  # the zero-shot evaluation is not redone
    assert final["dagger_rounds"][0] == first["dagger_rounds"][0] | {"wall_time_s": final["dagger_rounds"][0]
                                                                      ["wall_time_s"]}
    _same_policy(dagger_reference, out)
