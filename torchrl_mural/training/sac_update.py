"""SAC updates from a replay buffer: TorchRL's ``SACLoss`` (or ``CrossQLoss``), one optimizer, the target-network soft
update where there is one, and CrossQ's delayed actor updates."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.objectives import LossModule, SoftUpdate

__all__ = ["SACUpdater", "SAC_METRICS"]

SAC_METRICS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")


class SACUpdater:
    """Runs SAC updates: sample, loss, one optimizer step over actor, critics and temperature, soft update.

    Args:
        loss_module (LossModule): e.g. ``torchrl.objectives.SACLoss`` (its output holds ``loss_actor``,
            ``loss_qvalue``, ``loss_alpha``, ``alpha`` and ``entropy``).
        optimizer (torch.optim.Optimizer): over the loss's parameters.
        target_updater (SoftUpdate, optional): the target-network update, stepped after every optimizer step;
            ``None`` for a loss without target networks (``CrossQLoss``).
        policy_delay (int): critic updates per actor and temperature update (1: all three every step). Above 1
            the loss must offer ``qvalue_loss``, ``actor_loss`` and ``alpha_loss`` (``CrossQLoss`` does); the
            actor's metrics are then means over the steps that update it.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SACLoss
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> env = PointMazeEnv("zigzag", batch_size=[2])
        >>> net = torch.nn.Sequential(MLP(in_features=2, out_features=4, num_cells=[16]), NormalParamExtractor())
        >>> actor = ProbabilisticActor(TensorDictModule(net, ["observation"], ["loc", "scale"]), ["loc", "scale"],
        ...                            spec=env.action_spec_unbatched, distribution_class=TanhNormal)
        >>> qvalue = ValueOperator(MLP(in_features=4, out_features=1, num_cells=[16]), ["observation", "action"])
        >>> loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=32)
        >>> _ = rb.extend(next(iter(Collector(env, actor, frames_per_batch=100, total_frames=100))).reshape(-1))
        >>> updater = SACUpdater(loss, torch.optim.Adam(loss.parameters(), 3e-4), SoftUpdate(loss, tau=0.005))
        >>> metrics, sample = updater.update(rb, 5)
        >>> sorted(metrics)
        ['sac/alpha', 'sac/entropy', 'sac/loss_actor', 'sac/loss_alpha', 'sac/loss_qvalue']
    """

    def __init__(
        self,
        loss_module: LossModule,
        optimizer: torch.optim.Optimizer,
        target_updater: SoftUpdate | None,
        *,
        policy_delay: int = 1,
    ) -> None:
        if isinstance(policy_delay, bool) or not isinstance(policy_delay, int) or policy_delay < 1:
            raise ValueError(f"policy_delay must be an int >= 1, got {policy_delay!r}.")
        if policy_delay > 1 and not all(
            callable(getattr(loss_module, name, None)) for name in ("qvalue_loss", "actor_loss", "alpha_loss")
        ):
            raise ValueError(
                f"policy_delay={policy_delay} needs a loss with qvalue_loss, actor_loss and alpha_loss methods "
                f"(e.g. torchrl.objectives.CrossQLoss), got {type(loss_module).__name__}."
            )
        self.loss_module = loss_module
        self.optimizer = optimizer
        self.target_updater = target_updater
        self.policy_delay = policy_delay
        self.num_updates = 0  # updates done so far: the delayed actor steps fall on every policy_delay-th

    def update(
        self,
        replay_buffer: ReplayBuffer,
        num_updates: int,
        *,
        on_batch: Callable[[TensorDictBase], dict[str, float]] | None = None,
        epoch: int | None = None,
    ) -> tuple[dict[str, float], TensorDictBase | None]:
        """``num_updates`` updates on fresh samples; the mean of each loss metric (``sac/<name>``, and
        ``on_batch``'s own keys, e.g. the RND predictor trained on each batch) and the last sample.

        Raises ``FloatingPointError`` (with the update's numbers) when the loss is not finite, before the
        optimizer spreads it into every weight.
        """
        if isinstance(num_updates, bool) or not isinstance(num_updates, int) or num_updates < 0:
            raise ValueError(f"num_updates must be an int >= 0, got {num_updates!r}.")
        if self.policy_delay > 1:
            return self._delayed_updates(replay_buffer, num_updates, on_batch=on_batch, epoch=epoch)
        # The five loss metrics are summed as one detached tensor and read once at the end: no per-update
        # Python float per metric (issue 14's lean step). The finiteness check stays per update.
        loss_sums: torch.Tensor | None = None  # on the loss's device, made at the first update
        extra_sums: dict[str, float] = defaultdict(float)
        sample = None
        for update in range(num_updates):
            sample = replay_buffer.sample()
            loss_td = self.loss_module(sample)
            loss = loss_td["loss_actor"] + loss_td["loss_qvalue"] + loss_td["loss_alpha"]
            self._step(loss, lambda: {k: loss_td[k] for k in SAC_METRICS}, epoch, update)
            values = torch.stack([loss_td[key].detach().reshape(()) for key in SAC_METRICS])
            # float64 (where the device has it) gives the same means as summing Python floats
            values = values.to(torch.float32 if values.device.type == "mps" else torch.float64)
            loss_sums = values if loss_sums is None else loss_sums + values
            if on_batch is not None:
                for key, value in on_batch(sample).items():
                    extra_sums[key] += value
        metrics = {}
        if loss_sums is not None:
            metrics = {f"sac/{k}": v / num_updates for k, v in zip(SAC_METRICS, loss_sums.tolist())}
            metrics.update({(k if "/" in k else f"sac/{k}"): v / num_updates for k, v in extra_sums.items()})
        return metrics, sample

    def _step(self, loss: torch.Tensor, parts: Callable[[], dict], epoch: int | None, update: int) -> None:
        """One optimizer step on ``loss`` and the target update; a loss that is not finite raises with its
        ``parts()`` (built only then) before the optimizer spreads it into every weight."""
        if not torch.isfinite(loss):
            numbers = {k: float(v.detach()) for k, v in parts().items()}
            raise FloatingPointError(f"the SAC loss is not finite at epoch {epoch}, update {update}: {numbers}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if self.target_updater is not None:
            self.target_updater.step()
        self.num_updates += 1

    def _delayed_updates(
        self,
        replay_buffer: ReplayBuffer,
        num_updates: int,
        *,
        on_batch: Callable[[TensorDictBase], dict[str, float]] | None,
        epoch: int | None,
    ) -> tuple[dict[str, float], TensorDictBase | None]:
        """:meth:`update` with the critic stepped every update and the actor and temperature every
        ``policy_delay``-th (CrossQ's schedule), all through the one optimizer (a part without a loss has no
        gradient, so Adam leaves it and its moments alone)."""
        sums: dict[str, torch.Tensor | float] = {}  # detached tensors, read once at the end (as update())
        counts: dict[str, int] = defaultdict(int)
        sample = None
        for update in range(num_updates):
            sample = replay_buffer.sample()
            loss_qvalue, _ = self.loss_module.qvalue_loss(sample)
            parts = {"loss_qvalue": loss_qvalue}
            if self.num_updates % self.policy_delay == 0:
                loss_actor, actor_info = self.loss_module.actor_loss(sample)
                parts["loss_actor"] = loss_actor
                parts["loss_alpha"] = self.loss_module.alpha_loss(actor_info["log_prob"], sample)
                parts["entropy"] = -actor_info["log_prob"].mean()
            loss = sum(value for key, value in parts.items() if key != "entropy")
            parts["alpha"] = self.loss_module.log_alpha.detach().exp()  # the temperature this update used
            self._step(loss, lambda: parts, epoch, update)
            values = {key: value.detach().reshape(()).double() for key, value in parts.items()}
            if on_batch is not None:
                values.update({(k if "/" in k else f"sac/{k}"): v for k, v in on_batch(sample).items()})
            for key, value in values.items():
                sums[key] = sums.get(key, 0.0) + value
                counts[key] += 1
        metrics = {(k if "/" in k else f"sac/{k}"): float(v) / counts[k] for k, v in sums.items()}
        return metrics, sample

    def state_dict(self) -> dict:
        """``{"loss": ..., "optimizer": ...}`` (the checkpoint keys of the training script), and the update count
        where the actor's steps are delayed (the schedule resumes in phase)."""
        state = {"loss": self.loss_module.state_dict(), "optimizer": self.optimizer.state_dict()}
        if self.policy_delay > 1:
            state["num_updates"] = self.num_updates
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output (the optimizer's saved options, e.g. ``fused``, come with it)."""
        self.loss_module.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.num_updates = int(state.get("num_updates", 0))
