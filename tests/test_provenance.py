"""Every result a command writes names the command, the commit and the machine it was made with."""

import json
import re
import subprocess
import sys
from pathlib import Path

from infra import host

ROOT = Path(__file__).resolve().parents[1]


def test_provenance_names_command_commit_and_machine(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["benchmarks/x.py", "--episodes", "4"])
    p = host.provenance("cpu")
    assert p["command"] == "python benchmarks/x.py --episodes 4"
    assert p["machine"]["cpu_cores"] >= 1 and p["machine"]["device"] == "cpu"
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # a checkout: the commit, marked when tracked files differ from it
        assert re.fullmatch(head.stdout.strip() + r"(\+dirty)?", p["commit"])


def test_a_module_run_is_recorded_as_python_dash_m(tmp_path):
    """``python -m fidelity.oracle --help``-style runs are recorded with ``-m MODULE``, not the module's file."""
    script = "from infra.host import command_line; print(command_line())"
    (tmp_path / "probe_cmd.py").write_text(script)
    env = {**__import__("os").environ, "PYTHONPATH": f"{tmp_path}:{ROOT}"}
    as_module = subprocess.run([sys.executable, "-m", "probe_cmd", "--episodes", "4"], capture_output=True, text=True,
                               env=env, cwd=tmp_path)
    assert as_module.stdout.strip() == "python -m probe_cmd --episodes 4", as_module.stderr
    as_script = subprocess.run([sys.executable, "probe_cmd.py", "--x"], capture_output=True, text=True, env=env,
                               cwd=tmp_path)
    assert as_script.stdout.strip() == "python probe_cmd.py --x", as_script.stderr


def test_commit_from_the_environment_wins_over_a_copied_trees_own_git(monkeypatch, tmp_path):
    """A copied working tree may carry a ``.git`` of its own (not the project's history): the commit named in
    ``FORWARDER_COMMIT`` is the one recorded; without git and without it the commit is unknown."""
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "f.py").write_text("x = 1\n")
    subprocess.run(["git", "-C", str(tmp_path), "add", "."], check=True)
    subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c"],
                   check=True)
    monkeypatch.setenv("FORWARDER_COMMIT", "abc1234")
    assert host.git_commit(tmp_path) == "abc1234"
    monkeypatch.delenv("FORWARDER_COMMIT")
    assert host.git_commit(tmp_path) != "abc1234"
    monkeypatch.setattr(host.subprocess, "run", lambda *a, **k: (_ for _ in ()).throw(OSError("no git")))
    assert host.git_commit() == "unknown"


def test_every_result_writer_records_provenance():
    """The scripts and commands that write result JSON build it with ``provenance`` (command, commit, machine),
    not with the machine alone."""
    writers = [*sorted((ROOT / "benchmarks").glob("*.py")),
               *(ROOT / p for p in ("policies/evaluate.py", "policies/select.py", "fidelity/oracle.py",
                                   "fidelity/exudyn/env.py"))]
    for path in writers:
        text = path.read_text()
        if "atomic_write_json" not in text and "emit_json" not in text:
            continue
        assert '"machine": machine_info(' not in text, f"{path.name} records the machine without its command"
        assert "provenance(" in text or "made_by()" in text, f"{path.name} writes results without provenance"


def test_a_changed_result_file_does_not_mark_the_commit_dirty_but_changed_code_does(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "benchmarks" / "results" / "r.json").write_text("{}")
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "policies" / "checkpoints").mkdir(parents=True)
    (tmp_path / "policies" / "checkpoints" / "p_eval_cpu.json").write_text("{}")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True)
    (tmp_path / "benchmarks" / "results" / "r.json").write_text('{"a": 1}')  # a benchmark run wrote a result
    assert host.git_commit(tmp_path) == head.stdout.strip()
    (tmp_path / "policies" / "checkpoints" / "p_eval_cpu.json").unlink()  # a checkpoint's evaluation is rewritten
    assert host.git_commit(tmp_path) == head.stdout.strip()
    (tmp_path / "code.py").write_text("x = 2\n")
    assert host.git_commit(tmp_path) == head.stdout.strip() + "+dirty"


#: run records of how a shipped checkpoint was trained or fine-tuned (their settings are in the run's config and the
#: checkpoint's metadata; the checkpoint is fixed, so the run cannot be made again on later code)
TRAINING_RECORDS = ("benchmarks/results/training", "benchmarks/results/transfer")


def committed_results() -> list[Path]:
    files = [*(ROOT / "benchmarks" / "results").rglob("*.json"), *(ROOT / "transfer" / "results").rglob("*.json"),
             *(ROOT / "policies" / "checkpoints").glob("*_eval_*.json")]
    return sorted(f for f in files if not any(f.is_relative_to(ROOT / r) for r in TRAINING_RECORDS))


def test_every_committed_result_names_its_command_commit_and_machine():
    """Each committed result file (outside the training records) says which command made it, on which commit and on
    which machine."""
    files = committed_results()
    assert len(files) > 20
    lacking = {}
    for f in files:
        data = json.loads(f.read_text())
        missing = [k for k in ("command", "commit") if not data.get(k)]
        if not (data.get("machine") or data.get("device")):
            missing.append("machine")
        commit, command = str(data.get("commit") or ""), str(data.get("command") or "")
        if commit.endswith("+dirty") or commit == "unknown":
            missing.append(f"a clean commit (not {commit!r})")
        if command and not re.match(r"(\S+=\S+ )*python (-m [\w.]+|benchmarks/|tests/)", command):
            missing.append(f"a command a user can type in the checkout (not {command[:60]!r})")
        if missing:
            lacking[str(f.relative_to(ROOT))] = missing
    assert not lacking, lacking
