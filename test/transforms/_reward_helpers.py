"""Small builders shared by the reward-transform tests: a hand-made SAC learner and classifiers without a logit."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_mural.nml.base import SuccessClassifier


class SumSigmoidClassifier(SuccessClassifier):
    """``p(x) = sigmoid(w * sum(x) + b)`` with learnable w, b and *no* ``logit`` method (tests the fallback)."""

    def __init__(self, in_features: int) -> None:
        super().__init__()
        self.in_features = in_features
        self.w = nn.Parameter(torch.tensor(0.7))
        self.b = nn.Parameter(torch.tensor(-0.2))

    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.w * x.float().sum(-1) + self.b)


class ConstantClassifier(SuccessClassifier):
    """``p(x) = value`` everywhere (0 and 1 included, to exercise the eps clipping)."""

    def __init__(self, in_features: int, value: float) -> None:
        super().__init__()
        self.in_features = in_features
        self.value = value

    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full(x.shape[:-1], self.value, dtype=torch.float32)


class SACLearner:
    """A tiny SAC (TanhNormal actor, twin Q critic, SoftUpdate) built by hand, training on ``("next", reward_key)``."""

    def __init__(self, obs_dim: int, action_spec, *, reward_key="reward", obs_key="observation") -> None:
        act_dim = action_spec.shape[-1]
        actor_net = nn.Sequential(
            MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=[32, 32]), NormalParamExtractor()
        )
        self.actor = ProbabilisticActor(
            TensorDictModule(actor_net, in_keys=[obs_key], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
            return_log_prob=True,
        )
        qvalue = ValueOperator(
            MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=[32, 32]), in_keys=[obs_key, "action"]
        )
        self.loss = SACLoss(self.actor, qvalue, num_qvalue_nets=2, action_spec=action_spec)
        self.loss.set_keys(reward=reward_key)
        self.loss.make_value_estimator(gamma=0.99)
        self.updater = SoftUpdate(self.loss, eps=0.995)
        self.optim = torch.optim.Adam(self.loss.parameters(), lr=3e-4)

    def train(self, batch: TensorDictBase, steps: int = 2) -> list[float]:
        """Run ``steps`` SAC updates on ``batch`` (flattened); return the total losses."""
        batch = batch.reshape(-1)
        totals = []
        for _ in range(steps):
            out = self.loss(batch)
            total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
            self.optim.zero_grad()
            total.backward()
            self.optim.step()
            self.updater.step()
            totals.append(float(total.detach()))
        return totals
