# Sanity check of the RL machinery: SAC on a dense ground-truth reward exp(-maze_distance / 4) via the same script.
import sys
sys.path.insert(0, "/work/main/sota-implementations/mural")
import torch
from torch import nn
import mural
from torchrl_mural.nml.base import SuccessClassifier
from torchrl_mural.envs import PointMazeEnv

class DenseGT(SuccessClassifier):
    def __init__(self):
        super().__init__()
        self.in_features = 2
        self.env = PointMazeEnv("zigzag")
        self.dummy = nn.Parameter(torch.zeros(1))
    def fit(self, positives, negatives, **kw):
        return self
    def p_success(self, x):
        return torch.exp(-self.env.maze_distance(x) / 4.0).clamp(1e-6, 1 - 1e-6)

mural.make_classifier = lambda cfg, env: DenseGT()
if __name__ == "__main__":
    mural.main()
