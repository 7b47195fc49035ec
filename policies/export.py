"""Export a checkpoint's actor (with its observation normalizer) to TorchScript and ONNX.

``python -m policies.export --checkpoint PATH --out DIR`` writes ``DIR/policy_jit.pt`` and ``DIR/policy.onnx``; both
take the 53-value observation vector (``fidelity.task.OBSERVATION_LAYOUT``) and return the 6 actions. The checkpoint
and ``--out`` are checked before anything is built; both files are written atomically.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from fidelity import cli
from fidelity.lowfi.env import make_env
from policies.checkpoint import CheckpointError, validate_checkpoint
from policies.evaluate import SHIPPED, load_runner

NAMES = ("policy_jit.pt", "policy.onnx")


def export(checkpoint: Path, out: Path) -> tuple[Path, Path]:
    validate_checkpoint(checkpoint)
    env = make_env(1, backend="mjc", seed=0)
    runner = load_runner(checkpoint, env)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".export-"))
    try:  # exported beside the targets, then renamed over them
        runner.export_policy_to_jit(str(tmp), NAMES[0])
        runner.export_policy_to_onnx(str(tmp), NAMES[1])
        for path in sorted(tmp.iterdir()):  # with the ONNX file's external weights (policy.onnx.data), if any
            os.replace(path, out / path.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / NAMES[0], out / NAMES[1]


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python -m policies.export", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=SHIPPED)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    with cli.refusing(CheckpointError):
        cli.refuse_unwritable_dir(args.out)
        validate_checkpoint(args.checkpoint)
        paths = export(args.checkpoint, args.out)
    for path in paths:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
