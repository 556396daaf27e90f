"""Shared pytest fixtures: keep RNG state from leaking between tests, no display for MuJoCo."""
from __future__ import annotations

import os
import random

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "disable")
torch.set_flush_denormal(True)


@pytest.fixture(autouse=True)
def prevent_leaking_rng():
    torch_state = torch.get_rng_state()
    np_state = np.random.get_state()
    py_state = random.getstate()
    yield
    torch.set_rng_state(torch_state)
    np.random.set_state(np_state)
    random.setstate(py_state)
