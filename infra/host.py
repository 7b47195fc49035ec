"""Describe the computer a result was measured on (CPU model, cores, GPU) and how it was made, for every result JSON."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import torch

from infra.files import atomic_write_text


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(device: str = "cpu") -> dict:
    """``{"cpu": ..., "cpu_cores": ..., "gpu": ... or None, "device": ...}``."""
    info = {"cpu": cpu_model(), "cpu_cores": os.cpu_count(), "gpu": None, "device": device,
            "python": platform.python_version()}
    if str(device).startswith("cuda"):
        if torch.cuda.is_available():
            info["gpu"] = torch.cuda.get_device_name(0)
    return info


#: Folders of committed result files (relative to the checkout); changes there do not mark a commit ``+dirty``.
RESULT_FOLDERS = ("benchmarks/results", "transfer/results")
#: Committed result files outside those folders (glob patterns): the shipped checkpoints' evaluations.
RESULT_FILES = ("policies/checkpoints/*_eval_*.json",)


def git_commit(root: Path | None = None) -> str:
    """The commit of the checkout (or of the git work tree ``root``): ``FORWARDER_COMMIT`` where it is set (a copy
    of a checkout, e.g. a GPU machine's working tree, whose own ``.git``, if any, is not the project's history),
    else ``git rev-parse HEAD``, else ``"unknown"``. ``+dirty`` marks uncommitted changes to tracked files other
    than the committed results (:data:`RESULT_FOLDERS`, :data:`RESULT_FILES`: a benchmark run writes there, so a
    run after another would otherwise read as made on changed code)."""
    if os.environ.get("FORWARDER_COMMIT"):
        return os.environ["FORWARDER_COMMIT"]
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                    ".", *(f":(exclude){f}" for f in RESULT_FOLDERS),
                                    *(f":(exclude,glob){f}" for f in RESULT_FILES)],
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def command_line() -> str:
    """This process's command: ``python -m MODULE ARGS`` for a module run with ``-m`` (``sys.argv[0]`` is then the
    module's file), else ``python SCRIPT ARGS``."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    head = sys.argv[0] if sys.argv else ""
    if spec is not None and spec.name and spec.origin and head and os.path.abspath(head) == spec.origin:
        head = f"-m {spec.name.removesuffix('.__main__')}"
    return " ".join(["python", head, *sys.argv[1:]])


def made_by() -> dict:
    """The command that made a result (:func:`command_line`) and the commit of the code."""
    return {"command": command_line(), "commit": git_commit()}


def provenance(device: str = "cpu") -> dict:
    """What every result file names: the command that made it, the commit and the machine."""
    return {**made_by(), "machine": machine_info(device)}


def configure_torch_threads(device: str) -> None:
    """On the CPU, run torch single-threaded unless ``FORWARDER_TORCH_THREADS`` says otherwise.

    The small MLP's backward pass contends with the simulator for the cores when torch uses several OpenMP threads,
    and small batched ops gain nothing from threads (docs/design.md, training).
    """
    if str(device).startswith("cuda"):
        return

    torch.set_num_threads(int(os.environ.get("FORWARDER_TORCH_THREADS", "1")))


def emit_json(result: dict, path: Path | None = None, echo: bool = True) -> None:
    """Print a result as JSON (``echo``) and, if ``path`` is given, write it there atomically (creating the
    folder)."""
    text = json.dumps(result, indent=2)
    if echo:
        print(text)
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text + "\n")
