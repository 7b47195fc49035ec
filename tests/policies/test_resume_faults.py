"""policies.train resumes from damaged files: a truncated last.pt falls back to the newest intact checkpoint, a
truncated progress.json to its copy in last.json, metrics.csv is cut back to the resumed iteration, and a resume
with other settings is refused (``--force`` starts over). CPU, 8 worlds, 1-iteration chunks."""

import csv
import json
import os
import shutil
from pathlib import Path

import pytest
import torch

from infra.files import atomic_output
from policies import train as tr
from policies.checkpoint import CheckpointError, load_torch, save_torch
from policies.logging import read_metrics, truncate_metrics

BASE = ["--device", "cpu", "--num-envs", "8", "--stage-iterations", "2", "2", "--chunk", "1",
        "--num-steps-per-env", "8", "--seed", "0"]
ITERATIONS = 4  # two stages of two
STEPS_PER_ITERATION = 8 * 8


def train(out: Path, *extra: str) -> None:
    tr.main([*BASE, "--out", str(out), *extra])


@pytest.fixture(scope="module")
def paused(tmp_path_factory) -> Path:
    """A run stopped after 3 of its 4 iterations (stage 0 done, switched, 1 iteration of stage 1)."""
    out = tmp_path_factory.mktemp("paused") / "run"
    train(out, "--max-chunks", "3")
    progress = json.loads((out / "progress.json").read_text())
    assert progress["iterations_done"] == 3 and progress["stage"] == 1 and not progress["done"]
    return out


@pytest.fixture
def run(paused, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(paused, out)
    return out


def iterations(out: Path) -> list[int]:
    with open(out / "metrics.csv", newline="") as f:
        return [int(float(r["iteration"])) for r in csv.DictReader(f)]


def finished(out: Path) -> dict:
    progress = json.loads((out / "progress.json").read_text())
    assert progress["done"] and progress["iterations_done"] == ITERATIONS
    assert iterations(out) == list(range(ITERATIONS))  # every iteration logged once, none repeated
    return progress


def truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_truncated_last_pt_resumes_from_the_newest_intact_checkpoint(run, capsys):
    for name in ("last.pt", "model_2.pt", "best_stage1.pt"):  # every checkpoint of iteration 3
        truncate(run / name)
    train(run)
    out = capsys.readouterr().out
    assert all(f"skipping {name}" in out for name in ("last.pt", "model_2.pt", "best_stage1.pt"))
    assert "falling back to model_1.pt (iteration 2; the run had reached 3)" in out
    progress = finished(run)
    # iteration 2 ended stage 0: the resumed run switches again from stage 0's best model, logged once
    assert progress["stage_switch_env_steps"] == [2 * STEPS_PER_ITERATION]
    assert "stage 0 -> 1" in out
    assert torch.load(run / "last.pt", weights_only=True)["iter"] == ITERATIONS - 1


def test_damaged_progress_json_uses_its_copy_in_last_json(run, capsys):
    truncate(run / "progress.json")
    train(run)
    out = capsys.readouterr().out
    assert "progress.json is damaged" in out and "resumed from last.pt after 3 iterations" in out
    finished(run)


def test_metrics_csv_is_cut_back_to_the_resumed_iteration(run, capsys):
    fields, rows = read_metrics(run / "metrics.csv")
    assert [int(float(r["iteration"])) for r in rows] == [0, 1, 2]
    marker = next(f for f in fields if f.startswith("Loss/"))
    killed = [{**rows[-1], "iteration": it, marker: "12345"} for it in (3, 4)]  # a killed chunk's rows
    with open(run / "metrics.csv", "a", newline="") as f:
        csv.DictWriter(f, fieldnames=fields).writerows(killed)
        f.write("5,0.1")  # a row cut short by the kill
    train(run)
    assert "dropped 3 metrics.csv rows after iteration 3" in capsys.readouterr().out
    finished(run)
    _, rows = read_metrics(run / "metrics.csv")
    assert all(r[marker] != "12345" for r in rows)


def test_truncate_metrics_keeps_the_first_iterations_and_drops_damaged_rows(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("iteration,loss\n0,1.0\n1,0.5\n1.5x,0.4\n2,0.25\n3,0.1\n4")
    assert truncate_metrics(path, 3) == 3  # rows 3 and 4 and the unreadable one go
    assert path.read_text().splitlines() == ["iteration,loss", "0,1.0", "1,0.5", "2,0.25"]
    assert truncate_metrics(path, 3) == 0


def test_resume_with_other_settings_is_refused_naming_them_and_force_starts_over(run, capsys):
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    with pytest.raises(SystemExit) as exc:
        train(run, "--reward", "r1+r2r3", "--seed", "1")
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert "reward: 'r1r2+r3' -> 'r1+r2r3'" in err and "seed: 0 -> 1" in err and "--force" in err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before  # nothing touched

    train(run, "--reward", "r1+r2r3", "--seed", "1", "--force")
    progress = finished(run)
    assert progress["config"]["reward"] == "r1+r2r3" and progress["config"]["seed"] == 1
    meta = json.loads((run / "last.json").read_text())
    assert meta["reward"] == "r1+r2r3" and meta["seed"] == 1 and meta["iteration"] == ITERATIONS


def test_torch_files_are_written_atomically_and_damage_is_named(tmp_path):
    path = tmp_path / "dagger_data.pt"
    save_torch({"obs": torch.arange(1000.0)}, path)
    with pytest.raises(RuntimeError), atomic_output(path) as tmp:  # a write that dies half-way
        tmp.write_bytes(b"partial")
        raise RuntimeError("killed")
    assert torch.equal(load_torch(path)["obs"], torch.arange(1000.0))  # the previous file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["dagger_data.pt"]  # no temporary file left behind
    truncate(path)
    with pytest.raises(CheckpointError) as exc:
        load_torch(path, "DAgger data")
    msg = str(exc.value)
    assert str(path) in msg and "truncated" in msg and "weights_only" not in msg


def test_finetune_resume_falls_back_to_the_newest_intact_chunk_checkpoint(run, capsys):
    """transfer.finetune (PPO) picks its resume checkpoint the same way; its progress rolls back with it."""
    from transfer.finetune import TransferError, resume_checkpoint

    progress = {"iterations_done": 3, "best": {"iteration": 3, "score": 0.5}}
    assert resume_checkpoint(run, dict(progress)) == run / "last.pt"
    truncate(run / "last.pt")
    truncate(run / "model_2.pt")
    rolled = dict(progress)
    assert resume_checkpoint(run, rolled) == run / "model_1.pt"
    assert rolled == {"iterations_done": 2}  # the best model of iteration 3 is gone with the chunk
    assert "falling back to model_1.pt (iteration 2; the run had reached 3)" in capsys.readouterr().out
    for p in run.glob("model_*.pt"):
        truncate(p)
    with pytest.raises(TransferError, match="no intact checkpoint"):
        resume_checkpoint(run, dict(progress))


def test_atomic_writes_get_the_mode_of_a_plain_open(tmp_path):
    """The temporary file (mkstemp: 0600) is given the umask's mode before the rename, as open() would."""
    mask = os.umask(0o022)
    try:
        with atomic_output(tmp_path / "result.json") as tmp:
            tmp.write_text("{}")
        (tmp_path / "plain.json").write_text("{}")
    finally:
        os.umask(mask)
    assert ((tmp_path / "result.json").stat().st_mode & 0o777
            == (tmp_path / "plain.json").stat().st_mode & 0o777 == 0o644)


def test_a_run_from_before_progress_json_held_its_settings_is_compared_by_its_metadata(run, capsys):
    """A run whose progress.json (and its copy in last.json) holds no ``config``: the settings its checkpoint
    metadata names (then: reward, w, envs, seed, DR, start stage, warm start, processes) must match."""
    old_meta_keys = {"reward", "w", "num_envs", "seed", "ppo", "domain_randomization", "actuator_randomization",
                     "world_size", "start_stage", "init_from", "init_critic", "start_states", "stage", "iteration",
                     "progress"}
    progress = json.loads((run / "progress.json").read_text())
    del progress["config"]
    (run / "progress.json").write_text(json.dumps(progress))
    meta = {k: v for k, v in json.loads((run / "last.json").read_text()).items() if k in old_meta_keys}
    del meta["progress"]["config"]
    (run / "last.json").write_text(json.dumps(meta))
    with pytest.raises(SystemExit):
        train(run, "--seed", "1", "--reward-variant", "release")
    err = capsys.readouterr().err
    assert "(seed: 0 -> 1);" in err  # the metadata knows no reward variant: not compared
    train(run)
    progress = finished(run)
    assert progress["config"]["seed"] == 0 and progress["config"]["reward_variant"] == "paper"
