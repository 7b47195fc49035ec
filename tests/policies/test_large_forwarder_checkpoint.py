"""The shipped large-forwarder policy (``policies/checkpoints/large_forwarder_dart.pt``) records the machine it was
trained on: it loads on ``fidelity/machines/large_forwarder.toml`` without a warning and, on the paper forwarder, is
run with the one warning line of :func:`policies.checkpoint.check_machine` (same observation layout, other machine)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from fidelity.machine import PAPER_MACHINE_FILE, load_machine
from fidelity.task import NUM_ACTIONS, OBS_DIM, OBSERVATION_LAYOUT
from policies.checkpoint import check_machine, state_digest, validate_checkpoint
from policies.evaluate import SHIPPED

ROOT = Path(__file__).resolve().parents[2]
LARGE_FILE = ROOT / "fidelity" / "machines" / "large_forwarder.toml"
LARGE_CHECKPOINT = ROOT / "policies" / "checkpoints" / "large_forwarder_dart.pt"


def test_the_large_forwarder_policy_records_its_machine_and_fits_the_task():
    large = load_machine(LARGE_FILE)
    meta = json.loads(LARGE_CHECKPOINT.with_suffix(".json").read_text())
    assert meta["forwarder"] == large.identity() and meta["forwarder"]["name"] == "large-forwarder"
    assert meta["observation_layout"] == [list(x) for x in OBSERVATION_LAYOUT]
    assert (meta["obs_dim"], meta["num_actions"]) == (OBS_DIM, NUM_ACTIONS)
    data = validate_checkpoint(LARGE_CHECKPOINT)  # finite weights, the task's input/output sizes
    assert "optimizer_state_dict" not in data or not data["optimizer_state_dict"]  # shipped small
    # its own weights, not a copy of the paper forwarder's default policy
    assert state_digest(data["actor_state_dict"]) != state_digest(torch.load(SHIPPED, weights_only=True)
                                                                  ["actor_state_dict"])


def test_the_large_forwarder_policy_runs_silently_on_its_machine_and_is_warned_about_on_the_paper_one():
    large, paper = load_machine(LARGE_FILE), load_machine(PAPER_MACHINE_FILE)
    lines: list[str] = []
    check_machine(LARGE_CHECKPOINT, large.identity(), warn=lines.append)
    assert lines == []
    check_machine(LARGE_CHECKPOINT, paper.identity(), warn=lines.append)
    assert lines == [f"warning: checkpoint {LARGE_CHECKPOINT} was trained on machine 'large-forwarder' "
                     f"(sha256 {large.sha256[:12]}), this run uses 'paper-forwarder' (sha256 {paper.sha256[:12]}): "
                     f"other geometry, masses or drives"]
    # and the default policy (no machine record: the paper forwarder's) is warned about on the large machine
    lines.clear()
    check_machine(SHIPPED, large.identity(), warn=lines.append)
    assert len(lines) == 1 and "trained on machine 'paper-forwarder'" in lines[0] and "'large-forwarder'" in lines[0]
