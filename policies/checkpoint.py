"""Checkpoint files: validation before use (``weights_only`` loading, actor and critic shapes, metadata), atomic
writes, metadata sidecars and the fallback to the newest intact checkpoint of a run."""

from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path

import torch

from fidelity.machine import PAPER_MACHINE_FILE, load_machine
from fidelity.task import NUM_ACTIONS, OBS_DIM, OBSERVATION_LAYOUT
from infra.files import atomic_output, atomic_write_json
from policies.config import PPOConfig

REQUIRED_KEYS = ("actor_state_dict", "critic_state_dict")


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or made for another observation/action layout or network."""


def check_machine(path: Path | str, machine: dict, warn=None) -> None:
    """Check that the checkpoint at ``path`` fits the machine ``machine`` (:meth:`fidelity.machine.Machine.identity`,
    name and content hash) it is about to run on: a checkpoint whose metadata records another observation layout is
    refused (:class:`CheckpointError`); one trained on a machine with another content hash (other geometry, masses,
    drives) is run, with one warning line through ``warn`` (default: stderr). A checkpoint without a machine record
    was written before checkpoints recorded it, when the paper forwarder was the only machine: it counts as trained
    on that one."""
    path = Path(path)
    meta = read_meta(path)
    layout = meta.get("observation_layout")
    if layout is not None and layout != [list(x) for x in OBSERVATION_LAYOUT]:
        raise CheckpointError(f"checkpoint {path} was made for another observation layout ({len(layout)} entries in "
                              f"{meta_path(path).name}, this task has {len(OBSERVATION_LAYOUT)}); it cannot run here")
    trained = meta.get("forwarder")
    if not isinstance(trained, dict):
        trained = load_machine(PAPER_MACHINE_FILE).identity()
    if trained.get("sha256") != machine["sha256"]:
        line = (f"warning: checkpoint {path} was trained on machine {trained.get('name')!r} "
                f"(sha256 {str(trained.get('sha256'))[:12]}), this run uses {machine['name']!r} "
                f"(sha256 {machine['sha256'][:12]}): other geometry, masses or drives")
        (warn or (lambda text: print(text, file=sys.stderr, flush=True)))(line)


def state_digest(state: dict) -> str:
    """SHA-256 over a state dict's names and tensors: equal digests = the same weights."""
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def file_sha256(path: Path | str) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def meta_path(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def save_checkpoint_meta(path: Path | str, meta: dict) -> None:
    """Write ``<checkpoint>.json`` beside the checkpoint (training settings and the observation layout), atomically."""
    meta = {**meta, "obs_dim": OBS_DIM, "num_actions": NUM_ACTIONS,
            "observation_layout": [list(x) for x in OBSERVATION_LAYOUT]}
    atomic_write_json(meta_path(Path(path)), meta)


def save_torch(obj, path: Path | str) -> None:
    """``torch.save`` through a temporary file in the same folder and a rename: a kill mid-write keeps the old file."""
    with atomic_output(path) as tmp:
        torch.save(obj, tmp)


def load_torch(path: Path | str, what: str = "file") -> dict:
    """``torch.load(weights_only=True)`` on the CPU; a damaged or foreign file raises :class:`CheckpointError`
    naming the file (torch's own message suggests an unsafe reload, which is never the fix here)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} {path} does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        text = str(exc)
        code = re.search(r"GLOBAL ([\w.]+)", text)
        if code:  # a torch archive whose pickle names a callable: unpickling it could run code
            raise CheckpointError(f"{what} {path} holds Python objects other than tensors ({code.group(1)}), which "
                                  "safe loading refuses: loading it could run code, so it is not loaded") from None
        kind = ("truncated or damaged zip archive" if "PytorchStreamReader" in text or "zip" in text
                else "no torch zip archive" if "Weights only load failed" in text or "pickle" in text.lower()
                else type(exc).__name__)
        raise CheckpointError(f"{what} {path} cannot be read ({kind}): it is damaged, truncated or not written "
                              "by torch.save") from None


def read_meta(path: Path | str) -> dict:
    """The metadata sidecar of a checkpoint (``{}`` when there is none); a damaged one raises CheckpointError."""
    mp = meta_path(Path(path))
    if not mp.exists():
        return {}
    try:
        meta = json.loads(mp.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint metadata {mp} is not readable JSON ({exc.__class__.__name__}: "
                              f"{str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint metadata {mp} is not a JSON object")
    return meta


def _linear_shapes(state: dict) -> list[tuple[int, int]]:
    """(out, in) of the MLP's linear layers, in order."""
    return [tuple(v.shape) for k, v in state.items() if k.endswith("weight") and v.ndim == 2]


def _check_network(path: Path, name: str, state: dict, n_in: int, n_out: int, hidden: list[int] | None) -> None:
    shapes = _linear_shapes(state)
    if not shapes:
        raise CheckpointError(f"checkpoint {path}: the {name} has no linear layers")
    if shapes[0][1] != n_in:
        raise CheckpointError(f"checkpoint {path}: the {name} expects {shapes[0][1]} observations, this task has "
                              f"{n_in} (another observation layout)")
    if shapes[-1][0] != n_out:
        what = "actions" if name == "actor" else "values"
        raise CheckpointError(f"checkpoint {path}: the {name} outputs {shapes[-1][0]} {what}, this task needs {n_out}")
    if any(a[0] != b[1] for a, b in zip(shapes, shapes[1:])):
        raise CheckpointError(f"checkpoint {path}: the {name}'s layer shapes {shapes} do not chain")
    if hidden is not None and [s[0] for s in shapes[:-1]] != list(hidden):
        raise CheckpointError(f"checkpoint {path}: the {name}'s hidden layers are {[s[0] for s in shapes[:-1]]}, "
                              f"its metadata (ppo.hidden_dims) says {list(hidden)}")


def _check_finite(path: Path, name: str, state: dict) -> None:
    """Refuse a network whose weights (or normalizer statistics) hold NaN or infinite values, naming the tensor."""
    for key, value in state.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not torch.isfinite(value).all():
            bad = int((~torch.isfinite(value)).sum())
            what = "NaN" if torch.isnan(value).any() else "infinite"
            raise CheckpointError(f"checkpoint {path}: the {name}'s tensor {key} holds {what} values ({bad} of "
                                  f"{value.numel()} not finite); it is not a usable policy")


def validate_checkpoint(path: Path | str, obs_dim: int | None = None, num_actions: int | None = None) -> dict:
    """Load a checkpoint safely (``torch.load(weights_only=True)``) and check that its actor and critic fit this
    task's observation/action layout and the network its metadata describes and hold only finite numbers. Returns
    the loaded dict."""
    obs_dim = obs_dim or OBS_DIM
    num_actions = num_actions or NUM_ACTIONS
    path = Path(path)
    data = load_torch(path, "checkpoint")
    if not isinstance(data, dict) or any(k not in data for k in REQUIRED_KEYS):
        raise CheckpointError(f"checkpoint {path} is not an rsl-rl 5.x checkpoint (needs {REQUIRED_KEYS})")
    meta = read_meta(path)
    if meta.get("obs_dim", obs_dim) != obs_dim:
        raise CheckpointError(f"{meta_path(path)} says obs_dim {meta['obs_dim']}, this task has {obs_dim}")
    # the runner is rebuilt from the metadata's PPO settings, or the default network without metadata
    hidden = meta.get("ppo", {}).get("hidden_dims", PPOConfig().hidden_dims)
    _check_network(path, "actor", data["actor_state_dict"], obs_dim, num_actions, hidden)
    _check_network(path, "critic", data["critic_state_dict"], obs_dim, 1, hidden)
    for name in ("actor", "critic"):
        _check_finite(path, name, data[f"{name}_state_dict"])
    return data


# ------------------------------------------------------------------------------------------- resume fallback
def chunk_checkpoints(run: Path) -> list[tuple[int, Path]]:
    """rsl-rl's ``model_N.pt`` of a run as (iterations done = N + 1, path), newest first."""
    found = []
    for p in Path(run).glob("model_*.pt"):
        m = re.fullmatch(r"model_(\d+)\.pt", p.name)
        if m:
            found.append((int(m.group(1)) + 1, p))
    return sorted(found, reverse=True)


def newest_intact(candidates: list[tuple[int, Path]], log=print) -> tuple[int, Path, dict] | None:
    """The first of ``candidates`` ((iterations done, path), newest first) that loads, fits the task and holds that
    many iterations (rsl-rl's ``iter`` = the last finished iteration index), as (iterations done, path, loaded
    dict); every one passed over is reported through ``log``. None if none is intact."""
    for iterations, path in candidates:
        if not path.exists():
            continue
        try:
            data = validate_checkpoint(path)
        except CheckpointError as exc:
            log(f"resume: skipping {path.name}: {exc}")
            continue
        held = data.get("iter")
        if isinstance(held, int) and held + 1 != iterations:
            log(f"resume: skipping {path.name}: it holds {held + 1} iterations, the run's progress says {iterations}")
            continue
        return iterations, path, data
    return None
