"""What a command prints when the run itself is cut short: Ctrl-C gives one line and exit code 130, a full disk one
line naming the file and exit code 1 (also when torch's save only says "unexpected pos"), other errors pass through;
Exudyn worker processes die with the process that started them; one run per ``--out`` folder.

The entry points are run in-process with the failure raised inside them, plus three subprocesses: a real SIGINT to a
running ``python -m fidelity.exudyn``, a ``kill -9`` of a process whose Exudyn worker is busy, and a process holding
an ``--out`` lock.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from infra import cli, files
from infra.files import atomic_write_json
from policies import evaluate
from policies import train as tr
from policies.checkpoint import save_torch

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ["--device", "cpu", "--num-envs", "8", "--stage-iterations", "1", "1", "--chunk", "1",
         "--num-steps-per-env", "8", "--seed", "0"]


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def _stderr_lines(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


# ------------------------------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_in_a_resumable_command_is_one_line_and_exit_code_130(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tr, "make_training_env", _interrupt)
    with pytest.raises(SystemExit) as exc:
        tr.main([*TRAIN, "--out", str(tmp_path / "run")])
    assert exc.value.code == 130
    assert _stderr_lines(capsys) == ["interrupted; rerun the same command to resume"]


def test_ctrl_c_in_a_command_that_does_not_resume_says_interrupted(monkeypatch, capsys):
    monkeypatch.setattr(evaluate, "make_env", _interrupt)
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--episodes", "1", "--num-envs", "1", "--device", "cpu"])
    assert exc.value.code == 130
    assert _stderr_lines(capsys) == ["interrupted"]


def test_ctrl_c_during_the_cleanup_of_another_error_still_counts_as_ctrl_c(capsys):
    with pytest.raises(SystemExit) as exc, cli.reporting():
        try:
            raise KeyboardInterrupt
        finally:
            raise BrokenPipeError("worker gone")  # e.g. closing the workers after the Ctrl-C
    assert exc.value.code == 130 and _stderr_lines(capsys) == ["interrupted"]


def test_sigint_from_the_terminal_ends_a_run_with_workers_in_one_line(tmp_path):
    """Ctrl-C reaches the whole process group: the Exudyn workers ignore it, the parent prints one line."""
    r = subprocess.Popen([sys.executable, "-m", "fidelity.exudyn", "--oracle", "--workers", "1", "--num-envs", "1",
                          "--episodes", "1000"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        deadline = time.time() + 120
        while not _children(r.pid):  # the worker exists: the run is under way
            assert r.poll() is None and time.time() < deadline, r.communicate()
            time.sleep(0.2)
        time.sleep(3)  # the worker builds its world; the parent waits for it
        os.killpg(r.pid, signal.SIGINT)
        out, err = r.communicate(timeout=60)
    finally:
        if r.poll() is None:
            os.killpg(r.pid, signal.SIGKILL)
    assert r.returncode == 130, err
    assert err.splitlines() == ["interrupted"] and out == ""


# ------------------------------------------------------------------------------------------ workers die with the parent
def _children(pid: int) -> list[int]:
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    found.append(int(d.name))
            except (OSError, IndexError, ValueError):
                continue
    return found


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_exudyn_workers_die_with_a_killed_parent(tmp_path):
    """The parent is killed (SIGKILL) while its worker works through a long command: the worker goes at once instead
    of finishing the command first (30 s of resets here)."""
    script = tmp_path / "busy.py"
    script.write_text(textwrap.dedent("""
        import sys, time
        import numpy as np
        from fidelity.exudyn.sim import ExudynVecSim

        if __name__ == "__main__":
            sim = ExudynVecSim(1, workers=1)
            pose = np.array([3.0, 4.0, sim.spec.log.radius_m, 1.0, 0.0, 0.0, 0.0])
            sim.conns[0].send(("reset", [(0, np.zeros(9), pose)] * 10000))  # about 30 s of work for the worker
            print(sim.procs[0].pid, flush=True)
            time.sleep(120)
    """))
    r = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        worker = int(r.stdout.readline())
        assert _alive(worker)
        time.sleep(1)  # the worker is inside the command
        r.kill()
        r.wait(timeout=10)
        deadline = time.time() + 5
        while _alive(worker) and time.time() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the Exudyn worker outlived its killed parent"
    finally:
        if r.poll() is None:
            r.kill()


# ------------------------------------------------------------------------------------------- disk full
def test_disk_full_in_the_atomic_writer_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    target = tmp_path / "result.json"
    atomic_write_json(target, {"old": 1})

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(SystemExit) as exc, cli.reporting(resumes=True):
        atomic_write_json(target, {"new": 2})
    assert exc.value.code == 1
    assert _stderr_lines(capsys) == [f"error: disk full: cannot write {target} (No space left on device); free some "
                                     "space and rerun the same command to resume"]
    monkeypatch.undo()
    assert target.read_text() == '{\n  "old": 1\n}\n' and [p.name for p in tmp_path.iterdir()] == ["result.json"]


def _short_write(obj, f, *args, **kwargs):
    Path(f).write_bytes(b"PK\x03\x04 partial")
    raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 4544 vs 4450")


def test_a_failed_torch_save_on_a_full_disk_says_disk_full(tmp_path, monkeypatch, capsys):
    target = tmp_path / "dagger_data.pt"
    monkeypatch.setattr(torch, "save", _short_write)
    monkeypatch.setattr(files, "free_bytes", lambda folder: 12288)
    with pytest.raises(SystemExit) as exc, cli.reporting():
        save_torch({"obs": torch.zeros(3)}, target)
    assert exc.value.code == 1
    line, = _stderr_lines(capsys)
    assert line.startswith(f"error: disk full: cannot write {target} (No space left on device; 12288 bytes free")
    assert "unexpected pos" not in line and not target.exists()


def test_a_failed_torch_save_with_free_space_is_not_called_disk_full(tmp_path, monkeypatch):
    monkeypatch.setattr(torch, "save", _short_write)
    with pytest.raises(RuntimeError, match="unexpected pos"), cli.reporting():
        save_torch({"obs": torch.zeros(3)}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not ours"), cli.reporting():  # other errors pass through unchanged
        raise ValueError("not ours")
    with pytest.raises(OSError, match="Permission"), cli.reporting():
        raise OSError(errno.EACCES, "Permission denied", "x")


def test_disk_full_during_training_ends_in_one_line_and_keeps_the_run(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    monkeypatch.setattr(torch, "save", _short_write)
    monkeypatch.setattr(files, "free_bytes", lambda folder: 0)
    with pytest.raises(SystemExit) as exc:
        tr.main([*TRAIN, "--out", str(out)])
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("PPO:") for line in err[:-1]), err  # the progress bar, closed, then one line
    last = err[-1]
    assert last.startswith("error: disk full: cannot write ") and "rerun the same command to resume" in last
    assert ".pt (No space left on device" in last
    assert not list(out.glob(".*.tmp")) and not (out / cli.LOCK_NAME).exists()


# ------------------------------------------------------------------------------------------- one run per --out
def hold_lock(folder: Path) -> subprocess.Popen:
    """Another process holding ``folder``'s lock (until killed)."""
    code = (f"import sys, time\nfrom infra.cli import FolderLock\nFolderLock({str(folder)!r}).acquire()\n"
            "print('held', flush=True)\ntime.sleep(300)\n")
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_training_on_the_same_out_is_refused_naming_the_holder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    monkeypatch.setattr(tr, "make_training_env", lambda *a, **k: pytest.fail("work started"))
    holder = hold_lock(out)
    try:
        with pytest.raises(SystemExit) as exc:
            tr.main([*TRAIN, "--out", str(out)])
    finally:
        holder.kill()
        holder.wait()
    assert exc.value.code == 2
    assert _stderr_lines(capsys) == [f"error: --out {out} is in use by another run (pid {holder.pid}); wait for it "
                                     "to end or use another --out"]
    lock = cli.FolderLock(out).acquire()  # the kernel released the killed holder's lock
    lock.release()
    assert list(out.iterdir()) == []  # no run started; the lock file goes with its holder
