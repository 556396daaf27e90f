"""docs/extending.md walked through once: a toy classifier, a toy baseline and a toy maze, registered from a module of
one's own and a config folder of one's own, trained by the unchanged script (``plugins``, ``hydra.searchpath``)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_mural import builders
from torchrl_mural.envs import LAYOUTS

REPO = Path(__file__).resolve().parents[1]

PLUGIN = '''
"""A toy reward model and maze: what docs/extending.md asks a user to write."""
import torch

from torchrl_mural.builders import RewardModelEntry, register_reward_model
from torchrl_mural.envs import MazeLayout, register_layout
from torchrl_mural.nml import SuccessClassifier


class NearestExample(SuccessClassifier):
    """p(success | x) = exp(-d^2 / (2 width^2)), d the distance to the nearest positive example."""

    def __init__(self, in_features: int, width: float = 0.5):
        super().__init__()
        if width <= 0:
            raise ValueError(f"width must be > 0, got {width}.")
        self.in_features, self.width = in_features, float(width)
        self.positives = torch.zeros(1, in_features)

    def _extra_tensors(self):
        return {"positives": self.positives}

    def _set_extra_tensors(self, tensors):
        self.positives = tensors["positives"]

    def fit(self, positives, negatives, **kwargs):
        self.positives = positives.detach().reshape(-1, self.in_features).clone()
        return self

    def p_success(self, x):
        d = torch.cdist(x.reshape(-1, self.in_features), self.positives).min(-1).values
        p = torch.exp(-(d**2) / (2 * self.width**2)).clamp(1e-6, 1 - 1e-6)
        return p.reshape(x.shape[:-1])


register_reward_model(
    "nearest_example",
    RewardModelEntry("success", lambda kw, opt, ctx: NearestExample(ctx.in_features, **kw), constructor=NearestExample),
    replace=True,
)
register_layout(MazeLayout("open_square", walls=[((0.0, -1.0), (0.0, 1.0))], start=(-3.0, 0.0), goal=(3.0, 0.0)))
'''

CONFIGS = {
    "classifier/nearest_example.yaml": """
        name: nearest_example
        width: 0.75
        every_epochs: 1
        fit_steps: 1
        initial_fit_steps: 1
        negatives_per_fit: 64
    """,
    "baseline/nearest.yaml": """
        # @package _global_
        defaults:
          - override /classifier: nearest_example
        baseline:
          name: nearest
          reward: classifier
          reward_placement: refresh
          reward_type: prob
          score: state
          reward_scale: 1.0
          reward_shift: 0.0
          reward_cache: null
          count_bonus: null
          rnd: null
    """,
    "env/open_square.yaml": """
        name: open_square
        kind: point_maze
        layout: open_square
        shuffled_grid: false
        shuffle_seed: 0
        hidden_rewards: false
        max_episode_steps: 50
        goal_example_radius: 0.5
        num_goal_examples: 20
        classifier_keys: [observation]
    """,
}


@pytest.fixture(scope="module")
def own_project(tmp_path_factory):
    """A module of one's own (on the import path) and a config folder of one's own."""
    root = tmp_path_factory.mktemp("own_project")
    (root / "toy_mural_parts.py").write_text(PLUGIN)
    for name, text in CONFIGS.items():
        (root / "conf" / name).parent.mkdir(parents=True, exist_ok=True)
        (root / "conf" / name).write_text(textwrap.dedent(text).lstrip())
    # Imported by file path here (the script below gets the folder through PYTHONPATH).
    spec = importlib.util.spec_from_file_location("toy_mural_parts", root / "toy_mural_parts.py")
    sys.modules["toy_mural_parts"] = module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        yield root
    finally:
        sys.modules.pop("toy_mural_parts", None)
        builders.REWARD_MODELS.pop("nearest_example", None)
        LAYOUTS.pop("open_square", None)


OVERRIDES = ["env=open_square", "baseline=nearest", "preset=smoke"]


def _compose(root: Path, overrides: list[str]):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=[*overrides, f"hydra.searchpath=[file://{root / 'conf'}]"])


def test_the_registered_parts_build_from_the_config_of_ones_own(own_project):
    assert builders.REWARD_MODELS["nearest_example"].kind == "success"
    assert "nearest_example" in builders.success_classifiers()
    cfg = builders.resolve_config(_compose(own_project, OVERRIDES))
    assert cfg.classifier.name == "nearest_example" and cfg.env.layout == "open_square"
    env = builders.make_env(cfg, batch_size=2, seed=0)
    classifier = builders.make_classifier(cfg, env)
    assert type(classifier).__name__ == "NearestExample" and classifier.width == 0.75
    goal = torch.tensor([[3.0, 0.0]])
    classifier.fit(goal, torch.zeros(4, 2))
    p = classifier.p_success(torch.tensor([[3.0, 0.0], [-3.0, 0.0]]))
    assert p[0] > 0.99 and p[1] < 1e-3
    # The group is checked against the constructor: a key it does not take is named.
    with pytest.raises(ValueError, match=r"classifier=nearest_example does not take the key\(s\) \['depth'\]"):
        builders.make_classifier(_compose(own_project, [*OVERRIDES, "+classifier.depth=3"]), env)


def test_the_unchanged_script_trains_on_them(own_project, tmp_path):
    run_dir = tmp_path / "run"
    python_path = os.pathsep.join(p for p in (str(own_project), os.environ.get("PYTHONPATH")) if p)
    env = dict(os.environ, MUJOCO_GL="disable", PYTHONPATH=python_path)
    args = [
        *OVERRIDES,
        "plugins=[toy_mural_parts]",
        f"hydra.searchpath=[file://{own_project / 'conf'}]",
        "logger=csv",
        "num_threads=1",
        f"hydra.run.dir={run_dir}",
    ]
    out = subprocess.run(
        [sys.executable, str(REPO / "sota-implementations" / "mural" / "mural.py"), *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-4000:]
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    assert rows[-1]["classifier/p_success_goal"] > 0.9  # its own examples score near 1
    assert rows[-1]["classifier/p_success_visited"] < 0.5  # the start side of the square, far from the goal
    assert (run_dir / "pictures" / "epoch_0002.png").exists()
