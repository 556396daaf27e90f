"""Crash-safe checkpoints of a training run: versioned folders of state dicts plus the replay buffer's own dump.

Layout under ``folder``::

    latest                  # the name of the newest complete checkpoint (replaced atomically)
    ckpt_000000010/state.pt         # tensors, numbers, strings, lists and dicts only: weights_only=True
    ckpt_000000010/replay_buffer/   # TorchRL's dump (memmaps and JSON; its pickled prefetch state is removed)
    ckpt_000000020/...

A checkpoint is written under a temporary name, renamed into place when complete, and only then published in
``latest``; the previous ``keep - 1`` checkpoints stay on disk. A crash at any moment leaves ``latest`` naming a
complete checkpoint whose state and replay buffer belong together.
"""

from __future__ import annotations

from collections.abc import Collection

import hashlib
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
    "state_digest",
    "buffer_digest",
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


def _complete(folder: Path) -> list[Path]:
    return sorted(
        p for p in folder.glob("ckpt_*") if p.is_dir() and not p.name.endswith(".tmp") and (p / _STATE).exists()
    )


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The checkpoint folder named by ``latest`` (or, if that one is gone, the newest complete one), or ``None``."""
    folder = Path(folder)
    pointer = folder / _LATEST
    if pointer.exists():
        path = folder / pointer.read_text().strip()
        if (path / _STATE).exists():
            return path
    done = _complete(folder) if folder.exists() else []
    return done[-1] if done else None


def has_checkpoint(folder: str | Path) -> bool:
    return latest_checkpoint(folder) is not None


def _fsync_tree(path: Path) -> None:
    """Flush every file under ``path`` and the folders themselves, so a power loss cannot leave them half written."""
    for p in sorted(path.rglob("*")) + [path]:
        flags = os.O_RDONLY | (os.O_DIRECTORY if p.is_dir() else 0)
        try:
            fd = os.open(p, flags)
        except OSError:
            continue
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)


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
    preserve: Collection[int] = (),
) -> Path:
    """Write ``state`` and the replay buffer as checkpoint ``step`` under ``folder``; return its folder.

    ``state`` must hold only what ``torch.load(weights_only=True)`` accepts (tensors, numbers, strings, ``None``,
    and lists / tuples / dicts of them; use :func:`rng_state` for RNG states); this is checked *before* anything is
    written by a round trip through the safe loader's rules, so a bad state never replaces a good checkpoint.
    Checkpoints of the steps in ``preserve`` are never pruned (snapshots for later analysis, e.g. the CNML
    fidelity measure on a run's replay data at 10k / 50k / 150k states).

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
            # TorchRL pickles the prefetch settings; loading must never unpickle, and we never prefetch.
            (tmp / _BUFFER / "prefetch.pkl").unlink(missing_ok=True)
        _fsync_tree(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    final = folder / name
    current = latest_checkpoint(folder)
    if final.exists() and final != current:  # a leftover of an older run; never the one `latest` names
        shutil.rmtree(final, ignore_errors=True)
    if final.exists():  # re-saving the same step: move the old one aside until the new one is published
        os.replace(final, folder / f"{name}.old")
    os.replace(tmp, final)
    _fsync_tree(folder)
    _write_text_atomic(folder / _LATEST, name)
    shutil.rmtree(folder / f"{name}.old", ignore_errors=True)
    # Prune: keep this checkpoint and the newest `keep - 1` earlier ones.
    kept = {f"ckpt_{int(k):09d}" for k in preserve}
    earlier = [p for p in _complete(folder) if p.name < name and p.name not in kept]
    for old in earlier[: max(0, len(earlier) - (keep - 1))]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(
    folder: str | Path, replay_buffer: ReplayBuffer | None = None, *, step: int | None = None
) -> dict[str, Any]:
    """Read the newest checkpoint under ``folder``, or that of ``step`` (and refill ``replay_buffer`` in place).

    Loading never executes code from the file (``weights_only=True``). A truncated or corrupt file raises
    :class:`CheckpointError` naming it; older checkpoints in ``folder`` are left untouched.
    """
    folder = Path(folder)
    if step is None:
        path = latest_checkpoint(folder)
        if path is None:
            raise FileNotFoundError(
                f"No checkpoint in {folder} (expected {folder / _LATEST} naming a checkpoint folder)."
            )
    else:
        path = folder / f"ckpt_{int(step):09d}"
        if path not in _complete(folder):
            raise FileNotFoundError(
                f"No complete checkpoint of step {step} in {folder}; on disk: {[p.name for p in _complete(folder)]}."
            )
    try:
        state = torch.load(path / _STATE, weights_only=True)
    except Exception as err:
        older = sorted(p.name for p in folder.glob("ckpt_*") if p.is_dir() and p != path)
        raise CheckpointError(
            f"checkpoint {path / _STATE} is truncated or corrupt ({type(err).__name__}: {err}); earlier "
            f"checkpoints still on disk: {older or 'none'}."
        ) from err
    if replay_buffer is not None:
        if (path / _BUFFER / "prefetch.pkl").exists():
            raise CheckpointError(f"{path / _BUFFER} holds a pickle (prefetch.pkl); refusing to load it.")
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
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": {"version": int(version), "internal": torch.tensor(internal, dtype=torch.int64), "gauss": gauss},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(
        ("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"])
    )
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["internal"].tolist()), p["gauss"]))


def state_digest(module_or_state: torch.nn.Module | dict | None) -> str:
    """A short hash of a module's weights (or of a state dict), printed on resume so that a restart can be
    checked against its checkpoint.

    Examples:
        >>> import torch
        >>> from torchrl_mural.training import state_digest
        >>> torch.manual_seed(0); a = torch.nn.Linear(2, 1); b = torch.nn.Linear(2, 1)  # doctest: +ELLIPSIS
        <...>
        >>> state_digest(a) == state_digest(a.state_dict()), state_digest(a) == state_digest(b)
        (True, False)
    """
    if module_or_state is None:
        return "none"
    state = module_or_state.state_dict() if isinstance(module_or_state, torch.nn.Module) else module_or_state
    h = hashlib.sha1()

    def feed(key: str, value) -> None:  # tensors by bytes; nested extra states (optimizer, context) walked
        h.update(key.encode())
        if isinstance(value, torch.Tensor):
            h.update(value.detach().cpu().contiguous().numpy().tobytes())
        elif isinstance(value, dict):
            for k, v in sorted(value.items(), key=lambda kv: str(kv[0])):
                feed(f"{key}.{k}", v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                feed(f"{key}[{i}]", v)
        else:
            h.update(repr(value).encode())

    for key, value in sorted(state.items()):
        feed(key, value)
    return h.hexdigest()[:12]


def buffer_digest(replay_buffer: ReplayBuffer) -> str:
    """A short hash of every stored transition's tensors (printed on resume, compared with the checkpoint's)."""
    n = len(replay_buffer)
    if n == 0:
        return "empty"
    stored = replay_buffer.storage[:n].exclude("index")
    return state_digest({"/".join(k) if isinstance(k, tuple) else k: v for k, v in stored.items(True, True)})
