"""Export a checkpoint's actor (with its observation normalizer) to TorchScript and ONNX.

``python -m policies.export --checkpoint PATH --out DIR`` writes ``DIR/policy_jit.pt`` and ``DIR/policy.onnx``; both
take the 53-value observation vector (``fidelity.task.OBSERVATION_LAYOUT``) and return the 6 actions.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fidelity.lowfi.env import make_env
from policies.checkpoint import CheckpointError
from policies.evaluate import SHIPPED, load_runner


def export(checkpoint: Path, out: Path) -> tuple[Path, Path]:
    env = make_env(1, backend="mjc", seed=0)
    runner = load_runner(checkpoint, env)
    out.mkdir(parents=True, exist_ok=True)
    runner.export_policy_to_jit(str(out), "policy_jit.pt")
    runner.export_policy_to_onnx(str(out), "policy.onnx")
    return out / "policy_jit.pt", out / "policy.onnx"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=SHIPPED)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    try:
        for path in export(args.checkpoint, args.out):
            print(f"wrote {path}")
    except CheckpointError as exc:
        raise SystemExit(f"error: {exc}") from exc


if __name__ == "__main__":
    main()
