"""Checkpoint files: validation before use (``weights_only`` loading, observation layout) and metadata sidecars."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

from fidelity.task import NUM_ACTIONS, OBS_DIM, OBSERVATION_LAYOUT

REQUIRED_KEYS = ("actor_state_dict", "critic_state_dict")


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or made for another observation/action layout."""


def state_digest(state: dict) -> str:
    """SHA-256 over a state dict's names and tensors: equal digests = the same weights."""
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def meta_path(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def save_checkpoint_meta(path: Path | str, meta: dict) -> None:
    """Write ``<checkpoint>.json`` beside the checkpoint (training settings and the observation layout)."""
    meta = {**meta, "obs_dim": OBS_DIM, "num_actions": NUM_ACTIONS,
            "observation_layout": [list(x) for x in OBSERVATION_LAYOUT]}
    meta_path(Path(path)).write_text(json.dumps(meta, indent=2) + "\n")


def _first_linear_in_features(state: dict) -> int | None:
    weights = [(k, v) for k, v in state.items() if k.endswith("weight") and v.ndim == 2]
    return weights[0][1].shape[1] if weights else None


def _last_linear_out_features(state: dict) -> int | None:
    weights = [(k, v) for k, v in state.items() if k.endswith("weight") and v.ndim == 2]
    return weights[-1][1].shape[0] if weights else None


def validate_checkpoint(path: Path | str, obs_dim: int | None = None, num_actions: int | None = None) -> dict:
    """Load a checkpoint safely (``torch.load(weights_only=True)``) and check it fits this task's layout."""
    obs_dim = obs_dim or OBS_DIM
    num_actions = num_actions or NUM_ACTIONS
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad checkpoint
        raise CheckpointError(f"checkpoint {path} cannot be read as a torch weights file: {exc}") from exc
    if not isinstance(data, dict) or any(k not in data for k in REQUIRED_KEYS):
        raise CheckpointError(f"checkpoint {path} is not an rsl-rl 5.x checkpoint (needs {REQUIRED_KEYS})")
    actor = data["actor_state_dict"]
    n_in, n_out = _first_linear_in_features(actor), _last_linear_out_features(actor)
    if n_in != obs_dim:
        raise CheckpointError(f"checkpoint {path} expects {n_in} observations, this task has {obs_dim} "
                              "(another observation layout)")
    if n_out != num_actions:
        raise CheckpointError(f"checkpoint {path} outputs {n_out} actions, this task needs {num_actions}")
    meta_file = meta_path(path)
    if meta_file.exists():
        meta = json.loads(meta_file.read_text())
        if meta.get("obs_dim", obs_dim) != obs_dim:
            raise CheckpointError(f"{meta_file} says obs_dim {meta['obs_dim']}, this task has {obs_dim}")
    return data
