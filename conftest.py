"""Root pytest configuration: no display for MuJoCo, for the tests and the package's doctests alike."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "disable")
