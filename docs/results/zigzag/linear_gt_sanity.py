"""Sanity check of the RL side: the MURAL script with a linear ground-truth reward p = 1 - maze_distance / 17.

    python docs/results/zigzag/linear_gt_sanity.py --config-path "$PWD/conf" preset=cpu seed=0 num_threads=1 \
        collector.total_frames=30000 classifier=mle network.hidden_sizes=[128,128] optim.utd_ratio=1.0 \
        baseline.reward_scale=10 hydra.run.dir=runs/sanity_linear

The "classifier" is replaced by the ground truth (all rewards positive, in (0, 1) like MURAL's p_NML); with
``baseline.reward_shift=-1`` the same reward becomes -maze_distance / 17 <= 0.
"""
import sys
from pathlib import Path

import torch
from torch import nn
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "sota-implementations" / "mural"))
import mural  # noqa
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml.base import SuccessClassifier

class LinearGT(SuccessClassifier):
    def __init__(self):
        super().__init__()
        self.in_features = 2
        self.env = PointMazeEnv("zigzag")
        self.unused = nn.Parameter(torch.zeros(1))
    def fit(self, positives, negatives, **kwargs):
        return self
    def p_success(self, x):
        return (1 - self.env.maze_distance(x) / 17.0).clamp(1e-6, 1 - 1e-6)

mural.make_classifier = lambda cfg, env: LinearGT()
if __name__ == "__main__":
    mural.main()
