"""A killed and resumed ``transfer.finetune`` ends bit-identical to an uninterrupted run (DAgger and PPO, hydraulic
Exudyn worlds in this process): same final actor/critic weights, same report numbers, same evaluation traces.

The kills are simulated: ``--max-chunks 1`` stops a run at a round/chunk boundary (the CLI's pause), and an
exception raised inside a DAgger round — after the round wrote its samples, refit and ``last.pt`` but before
``progress.json`` recorded it — stands for a kill in the worst place. Wall times, real-time factors, the machine
and the output paths are the only fields allowed to differ.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from transfer import dagger
from transfer import finetune as ft

SMALL = ["--num-envs", "2", "--workers", "0", "--episodes", "2", "--episode-steps", "20", "--actuators", "hydraulic",
         "--seed", "3", "--no-progress", "--no-video", "--lowfi-backend", "mjc"]
# 2 refit rounds + 1 measuring round of 2 Exudyn episodes each; an anchor of 2 low-fi demonstrations
DAGGER = [*SMALL, "--method", "dagger", "--dagger-rounds", "2", "--dagger-episodes", "2", "--anchor-episodes", "2",
          "--dagger-epochs", "2"]
# 3 iterations of 8 steps × 2 worlds, one per chunk; the first trains the critic only
PPO = [*SMALL, "--method", "ppo", "--iterations", "3", "--chunk", "1", "--num-steps-per-env", "8",
       "--critic-warmup", "1"]
VARYING = ("wall_time_s", "real_time_factor", "/machine/", "/after/checkpoint")  # report keys allowed to differ


class _Killed(Exception):
    """Stands for the process being killed."""


def _run(ckpt: Path, out: Path, flags: list[str], *extra: str) -> dict:
    return ft.run(ft.build_parser().parse_args(["--checkpoint", str(ckpt), "--out", str(out), *flags, *extra]))


def _flat(d, pre: str = "") -> dict:
    if isinstance(d, dict):
        return {k: v for key, val in d.items() for k, v in _flat(val, f"{pre}/{key}").items()}
    if isinstance(d, list):
        return {k: v for i, val in enumerate(d) for k, v in _flat(val, f"{pre}[{i}]").items()}
    return {pre: d}


def _assert_same_run(a: Path, b: Path) -> None:
    for name in ("finetuned.pt", "last.pt"):
        sa, sb = (torch.load(d / name, weights_only=True) for d in (a, b))
        for part in ("actor_state_dict", "critic_state_dict"):
            diff = [k for k in sa[part] if not torch.equal(sa[part][k], sb[part][k])]
            assert not diff, f"{name} {part} differs in {diff}"
    ra, rb = (_flat(json.loads((d / "report.json").read_text())) for d in (a, b))
    assert ra.keys() == rb.keys()
    diff = {k: (ra[k], rb[k]) for k in ra if ra[k] != rb[k] and not any(v in k for v in VARYING)}
    assert not diff, f"report numbers differ: {diff}"
    assert ra["/after/hydraulic_energy_j"] > 0 and ra["/grapple_path_rmse_vs_lowfi_m/after"] > 0  # real numbers
    for name in ("traces_before.npz", "traces_after.npz"):
        ta, tb = (np.load(d / name) for d in (a, b))
        for key in ("p_gb", "pressures", "qpos"):
            np.testing.assert_array_equal(ta[key], tb[key], err_msg=f"{name} {key}")


def test_dagger_killed_inside_a_round_and_resumed_ends_identical(lowfi_checkpoint, tmp_path, monkeypatch):
    a, b = tmp_path / "uninterrupted", tmp_path / "resumed"
    assert _run(lowfi_checkpoint, a, DAGGER)["done"]

    first = _run(lowfi_checkpoint, b, DAGGER, "--max-chunks", "1")  # paused after round 0
    assert first["iterations_done"] == 1 and not first["done"]
    write_csv = dagger._write_round_csv

    def killed_before_the_record(path, rounds):
        if len(rounds) == 2:  # round 1 has saved its samples, its refit (last.pt) and maybe best.pt
            raise _Killed
        write_csv(path, rounds)

    monkeypatch.setattr(dagger, "_write_round_csv", killed_before_the_record)
    with pytest.raises(_Killed):
        _run(lowfi_checkpoint, b, DAGGER)
    monkeypatch.setattr(dagger, "_write_round_csv", write_csv)
    # the kill hit the window that matters: last.pt and the data are a round ahead of progress.json
    assert len(json.loads((b / "progress.json").read_text())["dagger_rounds"]) == 1
    assert torch.load(b / "last.pt", weights_only=True)["infos"] == {dagger.ROUNDS_DONE: 2}
    assert torch.load(b / "dagger_data.pt", weights_only=True)["obs"].shape[0] == 2 * 2 * 20  # rounds 0 and 1

    assert _run(lowfi_checkpoint, b, DAGGER)["done"]
    _assert_same_run(a, b)
    da, db = (torch.load(d / "dagger_data.pt", weights_only=True) for d in (a, b))
    assert da["obs"].shape[0] == 2 * 2 * 20  # the killed round's samples are not in it twice
    for key in ("anchor_obs", "anchor_act", "obs", "act"):
        assert torch.equal(da[key], db[key]), key
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()


def test_ppo_paused_every_chunk_and_resumed_ends_identical(lowfi_checkpoint, tmp_path):
    a, b = tmp_path / "uninterrupted", tmp_path / "resumed"
    assert _run(lowfi_checkpoint, a, PPO)["done"]
    calls = 0
    while not _run(lowfi_checkpoint, b, PPO, "--max-chunks", "1")["done"]:  # a new start for every chunk
        calls += 1
        assert calls < 3
    assert calls == 2
    _assert_same_run(a, b)
