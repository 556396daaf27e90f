"""Shared pytest fixtures: keep RNG state from leaking between tests, no display for MuJoCo, and the training
scripts loaded as modules (by file path; the import path is left as it is)."""

from __future__ import annotations

import importlib.util
import os
import random
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "disable")
torch.set_flush_denormal(True)
if os.environ.get("PYTEST_XDIST_WORKER"):
    # One thread per pytest-xdist worker (and for the scripts it starts): two 2-thread processes on 2 cores make
    # small ops ~10x slower (benchmarks/results/bench_epoch_threads*).
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True)
def prevent_leaking_rng():
    torch_state = torch.get_rng_state()
    np_state = np.random.get_state()
    py_state = random.getstate()
    yield
    torch.set_rng_state(torch_state)
    np.random.set_state(np_state)
    random.setstate(py_state)


REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "sota-implementations" / "mural"


def _load_module(name: str, path: Path) -> ModuleType:
    """Import ``path`` as module ``name`` (registered in ``sys.modules``, so a script's own ``import name`` of a
    sibling finds it); the test process's import path is left as it is."""
    if name in sys.modules and Path(getattr(sys.modules[name], "__file__", "")) == path:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def builders() -> ModuleType:
    """The config-driven builders the training script, reproduce scripts and benchmarks share."""
    from torchrl_mural import builders

    return builders


@pytest.fixture(scope="session")
def mural_script() -> ModuleType:
    """``sota-implementations/mural/mural.py`` as a module (its sibling ``utils`` is loaded first)."""
    _load_module("utils", SCRIPTS / "utils.py")
    return _load_module("mural", SCRIPTS / "mural.py")


@pytest.fixture(scope="session")
def reproduce_script():
    """``load(name)``: a script of ``sota-implementations/mural/reproduce/`` as a module (its sibling
    ``method_runs`` is loaded first, as its own imports expect)."""

    def load(name: str) -> ModuleType:
        _load_module("method_runs", SCRIPTS / "reproduce" / "method_runs.py")
        if name in ("shared_draw_probe", "online_gap_probe", "reward_probe"):  # they import cnml_fidelity
            _load_module("cnml_fidelity", SCRIPTS / "reproduce" / "cnml_fidelity.py")
        if name in ("robot", "exploration"):  # they import their sibling headline
            _load_module("headline", SCRIPTS / "reproduce" / "headline.py")
        if name == "exploration":  # and the figure scripts
            for sibling in ("hidden_rewards", "shuffled_maze"):
                _load_module(sibling, SCRIPTS / "reproduce" / f"{sibling}.py")
        return _load_module(name, SCRIPTS / "reproduce" / f"{name}.py")

    return load
