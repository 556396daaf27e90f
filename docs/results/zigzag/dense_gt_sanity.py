"""Sanity check of the RL side: the MURAL script with a dense ground-truth reward exp(-maze_distance / 4).

    python docs/results/zigzag/dense_gt_sanity.py --config-path "$PWD/conf" preset=cpu seed=0 num_threads=1 \
        collector.total_frames=40000 classifier=mle hydra.run.dir=runs/sanity_dense

The "classifier" is replaced by the ground truth, so only SAC, the buffer relabelling and evaluation are tested.
"""
import sys
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "sota-implementations" / "mural"))
import mural  # noqa: E402

from torchrl_mural.envs import PointMazeEnv  # noqa: E402
from torchrl_mural.nml.base import SuccessClassifier  # noqa: E402


class DenseGroundTruth(SuccessClassifier):
    def __init__(self):
        super().__init__()
        self.in_features = 2
        self.env = PointMazeEnv("zigzag")
        self.unused = nn.Parameter(torch.zeros(1))  # so that state_dict/checkpoints have something to hold

    def fit(self, positives, negatives, **kwargs):
        return self

    def p_success(self, x):
        return torch.exp(-self.env.maze_distance(x) / 4.0).clamp(1e-6, 1 - 1e-6)


mural.make_classifier = lambda cfg, env: DenseGroundTruth()

if __name__ == "__main__":
    mural.main()
