"""SAC's losses with the Q ensemble as stacked weights: the arithmetic of TorchRL's ``SACLoss`` without its
functional-parameter machinery."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.sac import compute_rsample_log_prob

__all__ = ["LeanSACLoss", "LeanSoftUpdate", "StackedQ"]


class StackedQ(nn.Module):
    """``N`` Q networks of one MLP architecture as stacked weights: ``Q_i(s, a) = MLP_i(cat(encoder(s), a))``,
    every layer one batched matmul over the ensemble (``torch.baddbmm``).

    Built from a critic ``module(observation, action)`` that is either a plain MLP of ``nn.Linear`` / ``nn.ReLU`` on
    ``cat(observation, action)`` or a :class:`~torchrl_mural.modules.EncodedMLP` (a fixed encoder of the observation
    in front of such an MLP, shared by every member and by the targets: it must have no trainable parameters);
    each member starts from the module's weights: :meth:`resample_members` draws them apart as ``SACLoss`` does,
    :meth:`load_members` sets others. (Identical members get identical gradients and stay identical: the min over
    the ensemble would be one critic.)

    Examples:
        >>> from torchrl.modules import MLP
        >>> q = StackedQ(MLP(in_features=5, out_features=1, num_cells=[8], activation_class=nn.ReLU), num_nets=2)
        >>> q(torch.zeros(4, 3), torch.zeros(4, 2)).shape
        torch.Size([2, 4])
    """

    def __init__(self, module: nn.Module, num_nets: int = 2) -> None:
        super().__init__()
        encoder = getattr(module, "encoder", None)
        if encoder is not None and any(p.requires_grad for p in encoder.parameters()):
            # one encoder serves every member and the targets: training it would tie them (SACLoss copies it per net)
            raise ValueError(
                "StackedQ shares the critic's encoder between its members and the targets, so it must have no "
                "trainable parameters; with a learnable encoding (network.fourier.learnable=true) use optim.loss=sac."
            )
        mlp = module.net if encoder is not None else module
        self.encoder = encoder
        layers = list(mlp.modules())[1:]
        linears = [m for m in layers if isinstance(m, nn.Linear)]
        others = [m for m in layers if not isinstance(m, (nn.Linear, nn.ReLU, nn.Sequential))]
        if not linears or others:
            raise ValueError(
                "StackedQ needs an MLP of nn.Linear and nn.ReLU layers (optionally behind an EncodedMLP encoder), "
                f"got layers {[type(m).__name__ for m in others] or 'without nn.Linear'}."
            )
        if linears[-1].out_features != 1:
            raise ValueError(f"the critic must output one value, got {linears[-1].out_features}.")
        self.num_nets = int(num_nets)
        # weights as [N, in, out] so that a layer is baddbmm(bias [N, 1, out], x [N, B, in], weight)
        self.weights = nn.ParameterList(
            nn.Parameter(lin.weight.detach().t().expand(self.num_nets, -1, -1).clone()) for lin in linears
        )
        self.biases = nn.ParameterList(
            nn.Parameter(lin.bias.detach()[None, None].expand(self.num_nets, 1, -1).clone()) for lin in linears
        )

    def inputs(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = observation if self.encoder is None else self.encoder(observation)
        return torch.cat([x, action.to(x.dtype)], dim=-1)

    def forward(
        self, observation: torch.Tensor, action: torch.Tensor, params: tuple[list, list] | None = None
    ) -> torch.Tensor:
        """``[N, B]`` values of ``B`` state-action pairs under every member (``params``: other weights and biases
        of the same shapes, e.g. the targets or detached copies)."""
        weights, biases = params if params is not None else (self.weights, self.biases)
        h = self.inputs(observation, action)
        h = h.expand(self.num_nets, *h.shape)
        last = len(weights) - 1
        for i, (w, b) in enumerate(zip(weights, biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.relu(h)
        return h.squeeze(-1)

    @torch.no_grad()
    def resample_members(self) -> None:
        """Draw every member afresh the way TorchRL's ``SACLoss`` expands one critic into its ensemble
        (``LossModule.convert_to_functional`` with ``expand_dim``): each parameter uniform between the module
        parameter's own minimum and maximum, layer by layer (weight, then bias), in nn.Linear layout. From the same
        random state both losses start from the same critics and leave the generator in the same state."""
        for w, b in zip(self.weights, self.biases):
            linear_w = w[0].t()  # the module's [out, in] weight (every member is a copy of it here)
            drawn = torch.empty(self.num_nets, *linear_w.shape, dtype=w.dtype, device=w.device)
            w.copy_(drawn.uniform_(linear_w.min().item(), linear_w.max().item()).transpose(-1, -2))
            linear_b = b[0, 0]
            drawn = torch.empty(self.num_nets, *linear_b.shape, dtype=b.dtype, device=b.device)
            b.copy_(drawn.uniform_(linear_b.min().item(), linear_b.max().item())[:, None])

    def load_members(self, weights: list[torch.Tensor], biases: list[torch.Tensor]) -> None:
        """Set the members' weights from ``[N, out, in]`` tensors (nn.Linear layout) and biases ``[N, out]``."""
        _copy_from_linear_layout((self.weights, self.biases), weights, biases)


def _copy_from_linear_layout(stacked: tuple, weights: list[torch.Tensor], biases: list[torch.Tensor]) -> None:
    """Copy ``[N, out, in]`` weights and ``[N, out]`` biases into stacked ones:
    ``([[N, in, out], ...], [[N, 1, out], ...])``."""
    with torch.no_grad():
        for mine, theirs in zip(stacked[0], weights):
            mine.copy_(theirs.transpose(-1, -2))
        for mine, theirs in zip(stacked[1], biases):
            mine.copy_(theirs[:, None])


class LeanSACLoss(LossModule):
    """SAC (v2: two Q nets, a learned temperature, target Q nets) with the Q ensemble as :class:`StackedQ`.

    The same losses as :class:`torchrl.objectives.SACLoss` with ``loss_function="l2"``, ``delay_qvalue=True``,
    ``delay_actor=False`` and a TD(0) target: ``loss_qvalue = mean_b Σ_i (Q_i(s, a) − y)²`` with
    ``y = r + γ (1 − terminated) min_i (Q'_i(s', a') − α log π(a'|s'))``; ``loss_actor = mean(α log π(ã|s) −
    min_i Q_i(s, ã))`` with the Q weights detached; ``loss_alpha = mean(−log α (log π(ã|s) + H_target))``. The actions
    are drawn in ``SACLoss``'s order (next state first), so with the same seed and parameters both give the same
    numbers. The members are drawn as ``SACLoss`` draws its ensemble (:meth:`StackedQ.resample_members`), so from
    the same random state the two losses start from the same critics. :meth:`update_targets` is the Polyak step of
    ``SoftUpdate``.

    Args:
        actor_network (ProbabilisticActor): the stochastic actor (reads ``observation``, samples ``action``).
        qvalue_network (TensorDictModule): a critic on ``["observation", "action"]`` (see :class:`StackedQ`).

    Keyword Args:
        num_qvalue_nets (int): ensemble size. Defaults to ``2``.
        gamma (float): discount. Defaults to ``0.99``.
        alpha_init (float): initial temperature. Defaults to ``1.0``.
        target_entropy (float or "auto"): ``"auto"`` is ``−dim(A)``. Defaults to ``"auto"``.
        resample_members (bool): draw the members apart as ``SACLoss`` does (``True``), or start each from the
            critic's own weights (``False``, e.g. to load others next, as :meth:`from_sac` does). Defaults to
            ``True``.

    Examples:
        >>> from tensordict.nn import NormalParamExtractor
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> net = nn.Sequential(MLP(in_features=3, out_features=4, num_cells=[8]), NormalParamExtractor())
        >>> actor = ProbabilisticActor(TensorDictModule(net, ["observation"], ["loc", "scale"]), ["loc", "scale"],
        ...                            spec=spec, distribution_class=TanhNormal)
        >>> q_net = MLP(in_features=5, out_features=1, num_cells=[8], activation_class=nn.ReLU)
        >>> qvalue = ValueOperator(q_net, ["observation", "action"])
        >>> loss = LeanSACLoss(actor, qvalue)
        >>> batch = TensorDict({"observation": torch.randn(6, 3), "action": torch.rand(6, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(6, 3), "reward": torch.randn(6, 1),
        ...              "terminated": torch.zeros(6, 1, dtype=torch.bool)}}, [6])
        >>> sorted(loss(batch).keys())
        ['alpha', 'entropy', 'loss_actor', 'loss_alpha', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the batch (set with :meth:`set_keys`).

        Attributes:
            observation (NestedKey): the state the actor and critics read. Defaults to ``"observation"``.
            action (NestedKey): Defaults to ``"action"``.
            reward (NestedKey): under ``"next"``. Defaults to ``"reward"``.
            terminated (NestedKey): under ``"next"``. Defaults to ``"terminated"``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"]

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule,
        *,
        num_qvalue_nets: int = 2,
        gamma: float = 0.99,
        alpha_init: float = 1.0,
        target_entropy: float | str = "auto",
        resample_members: bool = True,
    ) -> None:
        super().__init__()
        if list(qvalue_network.in_keys) != ["observation", "action"]:
            raise ValueError(f"LeanSACLoss needs a critic on ['observation', 'action'], got {qvalue_network.in_keys}.")
        self.actor_network = actor_network
        self.qvalue = StackedQ(qvalue_network.module, num_qvalue_nets)
        if resample_members:
            self.qvalue.resample_members()
        for i, (w, b) in enumerate(zip(self.qvalue.weights, self.qvalue.biases)):
            self.register_buffer(f"target_weight_{i}", w.detach().clone())
            self.register_buffer(f"target_bias_{i}", b.detach().clone())
        self.gamma = float(gamma)
        self.log_alpha = nn.Parameter(torch.tensor(float(alpha_init)).log())
        if target_entropy == "auto":
            spec = getattr(actor_network, "spec", None)
            action_spec = spec["action"] if spec is not None and "action" in spec.keys() else spec
            target_entropy = -float(action_spec.shape[-1])
        self.target_entropy = float(target_entropy)

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.observation, k.action, ("next", k.observation), ("next", k.reward), ("next", k.terminated)]

    def _targets(self) -> tuple[list, list]:
        n = len(self.qvalue.weights)
        return [getattr(self, f"target_weight_{i}") for i in range(n)], [
            getattr(self, f"target_bias_{i}") for i in range(n)
        ]

    @classmethod
    def from_sac(cls, sac: SACLoss, *, gamma: float) -> LeanSACLoss:
        """A lean loss with a ``SACLoss``'s actor, critics, targets and temperature (to compare the two)."""
        lean = cls(
            sac.actor_network,
            sac.qvalue_network,
            num_qvalue_nets=sac.num_qvalue_nets,
            gamma=gamma,
            target_entropy=float(sac.target_entropy),
            resample_members=False,
        )
        sac.actor_network_params.to_module(sac.actor_network)  # the actor module holds the trained weights
        lean.load_sac_critics(sac)
        with torch.no_grad():
            lean.log_alpha.copy_(sac.log_alpha)
        return lean

    def load_sac_critics(self, sac: SACLoss) -> None:
        """Copy a ``SACLoss``'s stacked critic and target critic parameters into this ensemble."""
        for params, (weights, biases) in (
            (sac.qvalue_network_params, (self.qvalue.weights, self.qvalue.biases)),
            (sac.target_qvalue_network_params, self._targets()),
        ):
            flat = params.flatten_keys()
            ws = [flat[k] for k in flat.keys() if k.endswith("weight")]
            bs = [flat[k] for k in flat.keys() if k.endswith("bias")]
            _copy_from_linear_layout((weights, biases), ws, bs)

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def _sample(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        with set_exploration_type(ExplorationType.RANDOM):
            return compute_rsample_log_prob(self.actor_network.get_dist(tensordict))

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        obs, action = tensordict.get(k.observation), tensordict.get(k.action)
        next_td = tensordict.get("next")
        alpha = self.alpha
        with torch.no_grad():  # the TD(0) target, actions drawn first as SACLoss does
            next_action, next_log_prob = self._sample(next_td.copy())
            next_q = self.qvalue(next_td.get(k.observation), next_action, self._targets())
            next_value = (next_q - alpha * next_log_prob).min(0)[0]
            reward = next_td.get(k.reward).squeeze(-1)
            not_terminated = (~next_td.get(k.terminated).squeeze(-1)).int()
            target = reward + self.gamma * not_terminated * next_value
        pred = self.qvalue(obs, action)
        loss_qvalue = (pred - target).pow(2).sum(0).mean()
        new_action, log_prob = self._sample(tensordict.copy())
        detached = ([w.detach() for w in self.qvalue.weights], [b.detach() for b in self.qvalue.biases])
        min_q = self.qvalue(obs, new_action, detached).min(0)[0]
        loss_actor = (alpha * log_prob - min_q).mean()
        loss_alpha = (-self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                "loss_alpha": loss_alpha,
                "alpha": alpha,
                "entropy": -log_prob.detach().mean(),
            },
            batch_size=[],
        )

    @torch.no_grad()
    def update_targets(self, tau: float) -> None:
        """The Polyak step ``θ' ← θ' + τ (θ − θ')`` (``SoftUpdate(loss, tau=tau)``)."""
        target_weights, target_biases = self._targets()
        for target, source in zip((*target_weights, *target_biases), (*self.qvalue.weights, *self.qvalue.biases)):
            target.lerp_(source, 1 - (1 - tau))  # SoftUpdate's weight, 1 - eps with eps = 1 - tau, to the bit


class LeanSoftUpdate:
    """``SoftUpdate``'s interface (``step()`` after each optimizer step) for a :class:`LeanSACLoss`.

    Examples:
        >>> LeanSoftUpdate(None, tau=0.0)
        Traceback (most recent call last):
        ...
        ValueError: tau must be in (0, 1], got 0.0.
    """

    def __init__(self, loss: LeanSACLoss, *, tau: float) -> None:
        if not 0.0 < float(tau) <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {tau!r}.")
        self.loss, self.tau = loss, float(tau)

    def step(self) -> None:
        self.loss.update_targets(self.tau)
