"""Data-parallel training path: 2 CPU processes with the gloo backend keep identical weights; rank 0 writes."""

import json
import subprocess
import sys


def test_two_process_gloo_training_keeps_ranks_in_sync(tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "policies.train", "--gpus", "2", "--device", "cpu", "--num-envs", "8",
           "--stage-iterations", "2", "2", "--chunk", "2", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    d0, d1 = (out / "rank0_params.sha256").read_text(), (out / "rank1_params.sha256").read_text()
    assert d0 == d1  # gradients all-reduced: both ranks hold the same policy
    progress = json.loads((out / "progress.json").read_text())
    assert progress["done"] and progress["env_steps"] == 4 * 32 * 8 * 2  # both ranks' samples counted
    meta = json.loads((out / "last.json").read_text())
    assert meta["world_size"] == 2
    assert (out / "last.pt").exists() and (out / "metrics.csv").exists()
