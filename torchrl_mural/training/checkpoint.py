"""Crash-safe checkpoints of a training run: one file of state dicts plus the replay buffer's own dump."""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch
from torchrl.data import ReplayBuffer

__all__ = ["save_checkpoint", "load_checkpoint", "has_checkpoint"]

_STATE = "state.pt"
_BUFFER = "replay_buffer"


def has_checkpoint(folder: str | Path) -> bool:
    return (Path(folder) / _STATE).exists()


def save_checkpoint(folder: str | Path, state: dict[str, Any], replay_buffer: ReplayBuffer | None = None) -> Path:
    """Write ``state`` (anything ``torch.save`` takes) and the replay buffer under ``folder``.

    Both are written to temporary names first and swapped in with ``os.replace``, so an interruption leaves the
    previous checkpoint intact.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if replay_buffer is not None:
        tmp_rb = folder / f"{_BUFFER}.tmp"
        shutil.rmtree(tmp_rb, ignore_errors=True)
        replay_buffer.dumps(tmp_rb)
        old = folder / f"{_BUFFER}.old"
        shutil.rmtree(old, ignore_errors=True)
        if (folder / _BUFFER).exists():
            os.replace(folder / _BUFFER, old)
        os.replace(tmp_rb, folder / _BUFFER)
        shutil.rmtree(old, ignore_errors=True)
    tmp = folder / f"{_STATE}.tmp"
    torch.save(state, tmp)
    os.replace(tmp, folder / _STATE)
    return folder / _STATE


def load_checkpoint(folder: str | Path, replay_buffer: ReplayBuffer | None = None) -> dict[str, Any]:
    """Read the state written by :func:`save_checkpoint` (and refill ``replay_buffer`` in place)."""
    folder = Path(folder)
    if not has_checkpoint(folder):
        raise FileNotFoundError(f"No checkpoint in {folder} (expected {folder / _STATE}).")
    state = torch.load(folder / _STATE, weights_only=False)
    if replay_buffer is not None:
        replay_buffer.loads(folder / _BUFFER)
    return state
