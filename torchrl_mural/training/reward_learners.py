"""The reward-learner protocol, and the trainers of the non-classifier reward models: the RND predictor (per SAC
batch) and DDL's distance (per epoch). The classifier's trainer is ``training.classifier_trainer``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer
from torchrl.objectives import RNDLoss

from torchrl_mural.data.trajectory_pairs import later_states, sample_trajectory_pairs
from torchrl_mural.objectives.ddl import DynamicalDistanceLoss
from torchrl_mural.transforms.bonus import RNDBonusTransform
from torchrl_mural.transforms.state_reward import gather_state

__all__ = ["RewardLearner", "RNDTrainer", "DistanceTrainer", "check_no_prefetch"]


def check_no_prefetch(replay_buffer: ReplayBuffer | None, who: str) -> None:
    """A clear error for a replay buffer that samples ahead on background threads (``prefetch=k``): its batches
    would be scored by a classifier of the past, racing with the classifier's in-place optimizer steps."""
    prefetch = getattr(replay_buffer, "_prefetch", False)
    if prefetch:
        raise ValueError(
            f"{who}: the replay buffer was built with prefetch={getattr(replay_buffer, '_prefetch_cap', prefetch)}; "
            "a learned reward needs sampling in the main thread: build it with prefetch=None."
        )


class RewardLearner:
    """What the training loop asks of everything that trains a reward model (the learner protocol).

    * :meth:`step` once per epoch, after the SAC updates: train if due, return diagnostics (or ``None`` when the
      model did not change);
    * :meth:`on_batch` on each SAC batch, for learners with ``trains_per_batch = True`` (the RND predictor);
    * :meth:`state_dict` / :meth:`load_state_dict` for checkpoints (the model's own weights are checkpointed
      with the model);
    * ``min_states``: the fewest stored states the first :meth:`step` accepts.

    Examples:
        >>> class Counter(RewardLearner):
        ...     def __init__(self):
        ...         self.calls = 0
        ...     def step(self, epoch):
        ...         self.calls += 1
        ...         return {"counter/calls": float(self.calls)}
        ...     def state_dict(self):
        ...         return {"calls": self.calls}
        ...     def load_state_dict(self, state):
        ...         self.calls = state["calls"]
        >>> Counter().step(0), Counter().on_batch(None), Counter.min_states
        ({'counter/calls': 1.0}, {}, 1)
    """

    min_states: int = 1
    trains_per_batch: bool = False

    def step(self, epoch: int) -> dict[str, float] | None:
        raise NotImplementedError(f"{type(self).__name__} must implement step(epoch).")

    def on_batch(self, batch: TensorDictBase) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        raise NotImplementedError(f"{type(self).__name__} must implement state_dict().")

    def load_state_dict(self, state: dict) -> None:
        raise NotImplementedError(f"{type(self).__name__} must implement load_state_dict(state).")


class RNDTrainer(RewardLearner):
    """Trains an :class:`~torchrl_mural.transforms.RNDBonusTransform`'s predictor with torchrl's ``RNDLoss``.

    As the authors (notes §3.3): one Adam step (lr 1e-4) per SAC update, on that update's batch, then the bonus
    normaliser moves towards the std of the batch's errors. The loss and the transform share the same modules.

    Args:
        transform (RNDBonusTransform): the bonus whose predictor is trained.

    Keyword Args:
        lr (float): Adam learning rate. Defaults to ``1e-4``.
        in_keys (sequence of NestedKey): the keys of the transform's state (a single key is read as is; several
            are concatenated into ``"_rnd_input"``). Defaults to the transform's ``in_keys``.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> t = RNDBonusTransform(nn.Linear(2, 8), nn.Linear(2, 8))
        >>> trainer = RNDTrainer(t, lr=1e-2)
        >>> batch = TensorDict({"observation": torch.randn(32, 2)}, [32])
        >>> first = trainer.on_batch(batch)["rnd/loss"]
        >>> last = [trainer.on_batch(batch)["rnd/loss"] for _ in range(50)][-1]
        >>> last < first
        True
    """

    trains_per_batch = True

    def __init__(self, transform: RNDBonusTransform, *, lr: float = 1e-4, in_keys: Sequence[NestedKey] | None = None):
        if not isinstance(transform, RNDBonusTransform):
            raise TypeError(f"transform must be an RNDBonusTransform, got {type(transform).__name__}.")
        self.transform = transform
        self.in_keys = list(in_keys) if in_keys is not None else list(transform.in_keys)
        self.loss = RNDLoss(transform.predictor, transform.target, update_fraction=1.0)
        self.loss.set_keys(observation=self.in_keys[0] if len(self.in_keys) == 1 else "_rnd_input")
        self.optimizer = torch.optim.Adam(transform.predictor.parameters(), lr=lr)

    def on_batch(self, batch: TensorDictBase) -> dict[str, float]:
        if len(self.in_keys) > 1:
            batch = batch.clone(False).set("_rnd_input", gather_state(self.transform, batch).to(torch.float32))
        loss = self.loss(batch)["loss_predictor"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.transform.update_normalizer(batch.get(self.loss.tensor_keys.observation).to(torch.float32))
        return {"rnd/loss": float(loss.detach()), "rnd/running_std": float(self.transform.running_std)}

    def step(self, epoch: int) -> None:
        return None

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])


class DistanceTrainer(RewardLearner):
    """Trains a dynamical distance on same-trajectory pairs from the replay buffer, on DDL's schedule.

    The authors take ``steps_per_train`` (N_d) gradient steps every ``train_every`` env steps (notes §3.4); with
    one call per epoch of ``frames_per_epoch`` env steps, an epoch takes ``frames_per_epoch / train_every * N_d``
    steps (the fractional part carried over to the next epoch). Loss: 0.5 MSE on the time gap, Adam 3e-4, batch 256.

    Args:
        loss (DynamicalDistanceLoss): the regression loss (holds the network).
        replay_buffer (ReplayBuffer): stored transitions (its storage is read directly, time-ordered).

    Keyword Args:
        frames_per_epoch (int): env steps between calls to :meth:`step`.
        train_every (int): env steps between trainings. Defaults to ``64``.
        steps_per_train (int): gradient steps per training (N_d). Defaults to ``2``.
        batch_size (int): pairs per step. Defaults to ``256``.
        max_gap (int): largest time gap drawn (the episode length). Defaults to ``100``.
        lr (float): Adam learning rate. Defaults to ``3e-4``.
        in_keys (sequence of NestedKey): state keys. Defaults to ``["observation"]``.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> from torchrl_mural.objectives import DynamicalDistance
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
        >>> batch = next(iter(Collector(PointMazeEnv("zigzag", batch_size=[2]), None, frames_per_batch=200,
        ...                             total_frames=200)))
        >>> _ = rb.extend(batch.reshape(-1))
        >>> trainer = DistanceTrainer(DynamicalDistanceLoss(DynamicalDistance(2, (16,))), rb, frames_per_epoch=200)
        >>> sorted(trainer.step(epoch=0))
        ['ddl/distance_error', 'ddl/loss']
        >>> trainer.steps_taken
        6
    """

    def __init__(
        self,
        loss: DynamicalDistanceLoss,
        replay_buffer: ReplayBuffer,
        *,
        frames_per_epoch: int,
        train_every: int = 64,
        steps_per_train: int = 2,
        batch_size: int = 256,
        max_gap: int = 100,
        lr: float = 3e-4,
        in_keys: Sequence[NestedKey] = ("observation",),
    ) -> None:
        for name, value in (
            ("frames_per_epoch", frames_per_epoch),
            ("train_every", train_every),
            ("steps_per_train", steps_per_train),
            ("batch_size", batch_size),
            ("max_gap", max_gap),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}.")
        self.loss = loss
        self.replay_buffer = replay_buffer
        self.steps_per_epoch = frames_per_epoch / train_every * steps_per_train
        self.batch_size = batch_size
        self.max_gap = max_gap
        self.in_keys = list(in_keys)
        self.optimizer = torch.optim.Adam(loss.parameters(), lr=lr)
        self.carry = 0.0
        self.steps_taken = 0  # gradient steps so far

    def step(self, epoch: int) -> dict[str, float] | None:
        self.carry += self.steps_per_epoch
        steps = int(self.carry)
        self.carry -= steps
        if steps == 0 or len(self.replay_buffer) == 0:
            return None
        storage = self.replay_buffer.storage[: len(self.replay_buffer)]
        later = later_states(storage)  # once per training: the storage does not change between its steps
        total_loss = total_err = 0.0
        for _ in range(steps):
            pairs = sample_trajectory_pairs(
                storage, self.batch_size, max_gap=self.max_gap, in_keys=self.in_keys, later=later
            )
            out = self.loss(pairs)
            self.optimizer.zero_grad(set_to_none=True)
            out["loss_distance"].backward()
            self.optimizer.step()
            total_loss += float(out["loss_distance"].detach())
            total_err += float(out["distance_error"])
        self.steps_taken += steps
        return {"ddl/loss": total_loss / steps, "ddl/distance_error": total_err / steps}

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "carry": self.carry, "steps_taken": self.steps_taken}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        # ("num_steps": the key of checkpoints written before the rename)
        self.carry = float(state["carry"])
        self.steps_taken = int(state["steps_taken"] if "steps_taken" in state else state["num_steps"])
