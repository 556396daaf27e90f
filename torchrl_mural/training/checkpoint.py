"""Crash-safe checkpoints of a training run: versioned folders of state dicts plus the replay buffer's own dump.

Layout under ``folder``::

    latest                  # the name of the newest complete checkpoint (replaced atomically)
    ckpt_000010/state.pt    # tensors, numbers, strings, lists and dicts only: loads with weights_only=True
    ckpt_000010/replay_buffer/
    ckpt_000020/...

A checkpoint is written under a temporary name, renamed into place when complete, and only then published in
``latest``; the previous ``keep - 1`` checkpoints stay on disk. A crash at any moment leaves ``latest`` naming a
complete checkpoint whose state and replay buffer belong together.
"""
from __future__ import annotations

import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.data import ReplayBuffer

__all__ = [
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "has_checkpoint",
    "latest_checkpoint",
    "rng_state",
    "set_rng_state",
]

_STATE = "state.pt"
_BUFFER = "replay_buffer"
_LATEST = "latest"


class CheckpointError(RuntimeError):
    """A checkpoint that exists but cannot be read (truncated, corrupt, or holding unsafe objects)."""


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The newest complete checkpoint folder under ``folder``, or ``None``."""
    pointer = Path(folder) / _LATEST
    if not pointer.exists():
        return None
    path = Path(folder) / pointer.read_text().strip()
    return path if (path / _STATE).exists() else None


def has_checkpoint(folder: str | Path) -> bool:
    return latest_checkpoint(folder) is not None


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_checkpoint(
    folder: str | Path,
    state: dict[str, Any],
    replay_buffer: ReplayBuffer | None = None,
    *,
    step: int,
    keep: int = 2,
) -> Path:
    """Write ``state`` and the replay buffer as checkpoint ``step`` under ``folder``; return its folder.

    ``state`` must hold only what ``torch.load(weights_only=True)`` accepts (tensors, numbers, strings, ``None``,
    and lists / tuples / dicts of them; use :func:`rng_state` for RNG states); this is checked *before* anything is
    written by a round trip through the safe loader's rules, so a bad state never replaces a good checkpoint.

    Examples:
        >>> import tempfile, torch
        >>> folder = tempfile.mkdtemp()
        >>> _ = save_checkpoint(folder, {"epoch": 1, "w": torch.ones(2)}, step=1)
        >>> load_checkpoint(folder)["epoch"]
        1
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}.")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    name = f"ckpt_{int(step):09d}"
    tmp = folder / f"{name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        torch.save(state, tmp / _STATE)
        try:
            torch.load(tmp / _STATE, weights_only=True)
        except Exception as err:
            raise TypeError(
                f"checkpoint state must be loadable with torch.load(weights_only=True) (tensors, numbers, strings, "
                f"containers of them): {err}"
            ) from err
        if replay_buffer is not None:
            replay_buffer.dumps(tmp / _BUFFER)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    final = folder / name
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    _write_text_atomic(folder / _LATEST, name)
    # Prune: keep the newest `keep` complete checkpoints.
    done = sorted(p for p in folder.glob("ckpt_*") if p.is_dir() and not p.name.endswith(".tmp"))
    for old in done[:-keep]:
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(folder: str | Path, replay_buffer: ReplayBuffer | None = None) -> dict[str, Any]:
    """Read the newest checkpoint under ``folder`` (and refill ``replay_buffer`` in place).

    Loading never executes code from the file (``weights_only=True``). A truncated or corrupt file raises
    :class:`CheckpointError` naming it; older checkpoints in ``folder`` are left untouched.
    """
    folder = Path(folder)
    path = latest_checkpoint(folder)
    if path is None:
        raise FileNotFoundError(f"No checkpoint in {folder} (expected {folder / _LATEST} naming a checkpoint folder).")
    try:
        state = torch.load(path / _STATE, weights_only=True)
    except Exception as err:
        older = sorted(p.name for p in folder.glob("ckpt_*") if p.is_dir() and p != path)
        raise CheckpointError(
            f"checkpoint {path / _STATE} is truncated or corrupt ({type(err).__name__}: {err}); earlier "
            f"checkpoints still on disk: {older or 'none'}."
        ) from err
    if replay_buffer is not None:
        try:
            replay_buffer.loads(path / _BUFFER)
        except Exception as err:
            raise CheckpointError(f"replay buffer dump {path / _BUFFER} cannot be read: {err}") from err
    return state


def rng_state() -> dict[str, Any]:
    """The torch, numpy and Python RNG states as safe-loadable values (tensors and ints)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss),
                  "cached_gaussian": float(cached)},
        "python": {"version": int(version), "internal": torch.tensor(internal, dtype=torch.int64),
                   "gauss": gauss},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["internal"].tolist()), p["gauss"]))
