"""Export a checkpoint's actor (with its observation normalizer) to TorchScript and ONNX.

``python -m policies.export --checkpoint PATH --out DIR`` writes ``DIR/policy_jit.pt`` and ``DIR/policy.onnx`` (with
its external weights ``DIR/policy.onnx.data`` when the ONNX exporter writes them) and lists every file it wrote; both
models take the 53-value observation vector (``fidelity.task.OBSERVATION_LAYOUT``) and return the 6 actions. The
checkpoint and ``--out`` are checked before anything is built — an existing output file is refused unless
``--force`` — and every file is written atomically.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from fidelity.lowfi.env import make_env
from infra import cli
from policies.checkpoint import CheckpointError, validate_checkpoint
from policies.evaluate import SHIPPED, load_runner

NAMES = ("policy_jit.pt", "policy.onnx")
#: every file an export can write: the two models and the ONNX model's external weights
OUTPUTS = (*NAMES, "policy.onnx.data")


def export(checkpoint: Path, out: Path) -> list[Path]:
    """Export ``checkpoint``'s actor into ``out``; returns every file written (the TorchScript model first, then the
    ONNX model and its external weights, if any). An ONNX weights file of an earlier export that this one does not
    write is removed (it belongs to the replaced ``policy.onnx``)."""
    validate_checkpoint(checkpoint)
    env = make_env(1, backend="mjc", seed=0)
    runner = load_runner(checkpoint, env)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".export-"))
    try:  # exported beside the targets, then renamed over them
        runner.export_policy_to_jit(str(tmp), NAMES[0])
        runner.export_policy_to_onnx(str(tmp), NAMES[1])
        made = {p.name for p in tmp.iterdir()}
        written = [out / name for name in OUTPUTS if name in made] + [out / n for n in sorted(made - set(OUTPUTS))]
        for path in written:  # with the ONNX file's external weights (policy.onnx.data), if any
            os.replace(tmp / path.name, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for name in set(OUTPUTS) - made:  # a stale policy.onnx.data of the replaced model
        (out / name).unlink(missing_ok=True)
    return written


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python -m policies.export", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=SHIPPED, help="rsl-rl checkpoint to export")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    cli.add_verbose(p)
    args = p.parse_args(argv)
    with cli.refusing(CheckpointError):
        cli.refuse_unwritable_dir(args.out)
        for name in OUTPUTS:
            cli.refuse_existing_output(args.out / name, "--out", args.force)
        validate_checkpoint(args.checkpoint)
        paths = export(args.checkpoint, args.out)
    for path in paths:
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
