"""Runs and checkpoints record the machine file (name + content hash): a resume on another machine is refused, a
policy on another observation layout is refused and on another machine warned about; every command takes
``--machine`` from the one shared flag."""

from __future__ import annotations

import importlib
import importlib.util
import json
import shutil
import sys
from pathlib import Path

import pytest

from fidelity.machine import PAPER_MACHINE_FILE, load_machine, machine_file
from fidelity.task import OBSERVATION_LAYOUT
from infra import cli
from policies import evaluate
from policies import train as train_mod
from policies.checkpoint import CheckpointError, check_machine
from policies.config import TrainConfig, TrainControl
from transfer import finetune

PAPER = load_machine()
ROOT = Path(__file__).resolve().parents[2]


def _other_machine(tmp_path: Path) -> Path:
    path = tmp_path / "heavier.toml"
    path.write_text(PAPER_MACHINE_FILE.read_text().replace('name = "paper-forwarder"', 'name = "heavier"')
                    .replace("mass_kg = 171.0", "mass_kg = 190.0"))
    return path


def _checkpoint(tmp_path: Path, **meta) -> Path:
    """A checkpoint path whose metadata sidecar holds ``meta`` (check_machine reads only the sidecar)."""
    path = tmp_path / "policy.pt"
    path.with_suffix(".json").write_text(json.dumps(meta))
    return path


def test_a_policy_from_another_machine_is_run_with_one_warning(tmp_path):
    other = load_machine(_other_machine(tmp_path))
    assert other.sha256 != PAPER.sha256
    lines: list[str] = []
    ck = _checkpoint(tmp_path, forwarder=PAPER.identity(), observation_layout=[list(x) for x in OBSERVATION_LAYOUT])
    check_machine(ck, PAPER.identity(), warn=lines.append)
    assert lines == []
    check_machine(ck, other.identity(), warn=lines.append)
    (line,) = lines
    assert line == (f"warning: checkpoint {ck} was trained on machine 'paper-forwarder' (sha256 {PAPER.sha256[:12]}), "
                    f"this run uses 'heavier' (sha256 {other.sha256[:12]}): other geometry, masses or drives")


def test_a_policy_for_another_observation_layout_is_refused(tmp_path):
    ck = _checkpoint(tmp_path, forwarder=PAPER.identity(), observation_layout=[["p_gb", 3]])
    with pytest.raises(CheckpointError, match=r"was made for another observation layout \(1 entries in policy.json, "
                                              rf"this task has {len(OBSERVATION_LAYOUT)}\); it cannot run here"):
        check_machine(ck, PAPER.identity(), warn=pytest.fail)


def test_a_checkpoint_without_a_machine_record_counts_as_the_paper_forwarders(tmp_path):
    ck = _checkpoint(tmp_path, reward="r1r2+r3")
    check_machine(ck, PAPER.identity(), warn=pytest.fail)
    lines: list[str] = []
    check_machine(ck, load_machine(_other_machine(tmp_path)).identity(), warn=lines.append)
    assert len(lines) == 1 and "was trained on machine 'paper-forwarder'" in lines[0]


def test_training_runs_record_the_machine_by_name_and_content_not_by_place(tmp_path):
    copy = tmp_path / "same.toml"
    shutil.copy(PAPER_MACHINE_FILE, copy)
    a = train_mod.run_config(TrainConfig(), 1)
    b = train_mod.run_config(TrainConfig(machine=copy), 1)
    assert a == b and a["forwarder"] == {"name": "paper-forwarder", "sha256": PAPER.sha256}
    assert "machine" not in a and set(a) == set(train_mod.CONFIG_KEYS)
    other = train_mod.run_config(TrainConfig(machine=_other_machine(tmp_path)), 1)
    diff = cli.config_differences(a, other)
    assert len(diff) == 1 and diff[0].startswith("forwarder: {'name': 'paper-forwarder'")


def test_a_bad_machine_file_stops_training_before_any_work(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_MACHINE_FILE.read_text().replace("mass_kg = 171.0", "mass_kg = 0.0"))
    with pytest.raises(cli.CliError, match=r"bad.toml: \[links.boom\] mass_kg must be positive, got 0.0$"):
        train_mod.check_config(TrainConfig(machine=bad), TrainControl(out=tmp_path / "run"))
    assert not (tmp_path / "run").exists()


def test_finetune_records_the_machine_and_its_checkpoints_carry_it(tmp_path):
    args = finetune.build_parser().parse_args(["--out", str(tmp_path / "ft"), "--checkpoint", str(evaluate.SHIPPED),
                                               "--machine", str(_other_machine(tmp_path))])
    config = finetune._config(args)
    assert config["forwarder"]["name"] == "heavier" and "machine" not in config
    assert set(config) == set(finetune.CONFIG_KEYS)
    _, meta = finetune.check_inputs(args)  # the shipped policy (paper machine) on another machine: a warning
    assert meta["forwarder"] == load_machine(args.machine).identity()


class _Parser(BaseException):
    """Carries the parser out of a ``main`` (a BaseException: no ``except Exception`` of a command stops it)."""

    def __init__(self, parser) -> None:
        super().__init__()
        self.parser = parser


def _main(name: str):
    if name.endswith(".py"):
        spec = importlib.util.spec_from_file_location("machine_flag_" + Path(name).stem, ROOT / name)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        return module.main
    return importlib.import_module(name).main


@pytest.mark.parametrize("name", ["fidelity.lowfi.mjcf", "fidelity.oracle", "fidelity.exudyn.env", "policies.train",
                                  "policies.pretrain", "policies.evaluate", "transfer.finetune", "fidelity.crane_fmu",
                                  "benchmarks/compare_fidelity.py"])
def test_every_entry_point_takes_the_one_machine_flag(name, monkeypatch):
    """The first parser each command reads has ``--machine`` with the shared type and the paper file as default."""
    def hand_back(self, args=None, namespace=None):
        raise _Parser(self)

    monkeypatch.setattr(cli.ArgumentParser, "parse_known_args", hand_back)
    with pytest.raises(_Parser) as caught:
        _main(name)([])
    (action,) = [a for a in caught.value.parser._actions if "--machine" in a.option_strings]
    assert action.default == PAPER_MACHINE_FILE and action.type is machine_file and action.metavar == "FILE"


def test_evaluate_refuses_a_policy_for_another_layout_before_any_work(tmp_path, capsys):
    ck = tmp_path / "policy.pt"
    shutil.copy(evaluate.SHIPPED, ck)
    meta = json.loads(evaluate.SHIPPED.with_suffix(".json").read_text())
    ck.with_suffix(".json").write_text(json.dumps({**meta, "observation_layout": [["p_gb", 3]]}))
    with pytest.raises(SystemExit) as info:
        evaluate.main(["--checkpoint", str(ck), "--episodes", "1"])
    assert info.value.code == cli.USAGE_EXIT_CODE
    assert "was made for another observation layout" in capsys.readouterr().err
