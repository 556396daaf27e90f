"""The learned reward of a run in one object: its transforms, their learners, where rewards are written, and state."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import ReplayBuffer
from torchrl.envs import Compose, Transform

from torchrl_mural.training.reward_learners import RewardLearner, check_no_prefetch
from torchrl_mural.transforms import (
    AddEnvRewardTransform,
    GridRewardCache,
    KeepEnvRewardTransform,
    OracleDistanceRewardTransform,
    StateBonusTransform,
    StateRewardTransform,
)

__all__ = ["PLACEMENTS", "RewardPipeline", "relabel_storage"]

PLACEMENTS = ("collector", "replay_buffer", "refresh")


def _check_learned_reward_first(transforms: Sequence[Transform], who: str) -> None:
    """Relabelling stored rewards needs an overwriting reward first: a bonus alone would add up across refreshes."""
    if transforms and isinstance(transforms[0], StateBonusTransform):
        raise ValueError(f"{who} needs a learned reward first (a bonus alone would add up across refreshes).")


def relabel_storage(replay_buffer: ReplayBuffer, transforms: Sequence[Transform], chunk: int = 16384) -> None:
    """Rewrite ``("next", "reward")`` of every stored transition with the current reward models.

    The learned reward overwrites, then each bonus adds its current value (``relabel`` never counts); the
    storage is rewritten in place, in chunks of ``chunk`` transitions (no new length, no cursor move).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mural.transforms import OracleDistanceRewardTransform
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({"next": {"reward": torch.zeros(4, 1), "maze_distance": torch.ones(4, 1)}}, [4]))
        >>> relabel_storage(rb, [OracleDistanceRewardTransform(scale=0.5)])
        >>> rb.storage[:4]["next", "reward"].flatten().tolist()
        [-0.5, -0.5, -0.5, -0.5]
    """
    _check_learned_reward_first(transforms, "relabel_storage")
    n = len(replay_buffer)
    storage = replay_buffer.storage
    for start in range(0, n, chunk):
        index = torch.arange(start, min(start + chunk, n))
        td = storage[index]
        for t in transforms:
            t.relabel(td)
        storage.set(index, td, set_cursor=False)


class _Timed:
    """A callable that adds its wall time to ``timings[name]`` (the labelling inside the collector)."""

    def __init__(self, fn: Callable, timings: dict, name: str) -> None:
        self.fn, self.timings, self.name = fn, timings, name

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.timings[self.name] += time.perf_counter() - start
        return out


class RewardPipeline:
    """The learned reward of a run: its ordered transforms, the learners that train their models, the placement
    of the labelling, and their state.

    The transforms come in order: the learned reward (overwrites ``("next", "reward")``), then the bonuses that
    add to it, then optionally :class:`~torchrl_mural.transforms.AddEnvRewardTransform`. ``placement`` says when
    transitions get their reward:

    * ``"collector"``: once, when collected (the authors' choice; :attr:`postproc` of the collector);
    * ``"replay_buffer"``: on every sampled SAC batch, with the current models (the transforms are appended to
      the replay buffer);
    * ``"refresh"``: when collected, and every stored transition again after the models change
      (:meth:`after_update`), so SAC trains on current rewards at one query per stored state per update.

    Whatever the placement, :attr:`postproc` first keeps the env's own reward as ``("next", "env_reward")``.

    Args:
        transforms (sequence of Transform): the reward transforms, learned reward first (may be empty: the env's
            own reward is used).
        learners (mapping of str to RewardLearner): what trains the models, by name (checkpoint keys).

    Keyword Args:
        placement (str): ``"collector"``, ``"replay_buffer"`` or ``"refresh"``. Defaults to ``"refresh"`` (the
            training script's default for MURAL).
        replay_buffer (ReplayBuffer, optional): the run's buffer: gets the transforms with ``"replay_buffer"`` and
            is relabelled with ``"refresh"`` (required by those two placements when there are transforms).
        model (nn.Module, optional): the reward model (classifier or distance network); its state is part of
            :meth:`state_dict`.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mural.envs import PointMazeEnv
        >>> from torchrl_mural.nml import TabularCNML
        >>> from torchrl_mural.data import GridDiscretizer
        >>> from torchrl_mural.training import ClassifierTrainer
        >>> from torchrl_mural.transforms import ClassifierRewardTransform
        >>> env = PointMazeEnv("zigzag", batch_size=[2])
        >>> clf = TabularCNML(discretizer=GridDiscretizer(torch.full((2,), -4.0), torch.full((2,), 4.0), 8))
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=16)
        >>> reward = ClassifierRewardTransform(clf, score="state")
        >>> trainer = ClassifierTrainer(clf, env.goal_examples(20), rb, negatives_per_fit=None)
        >>> pipeline = RewardPipeline(
        ...     [reward], {"classifier": trainer}, placement="refresh", replay_buffer=rb, model=clf
        ... )
        >>> collector = Collector(env, None, frames_per_batch=100, total_frames=100, postproc=pipeline.postproc)
        >>> _ = rb.extend(next(iter(collector)).reshape(-1))
        >>> sorted(pipeline.step(epoch=0))
        ['classifier/p_success_goal', 'classifier/p_success_visited']
        >>> pipeline.after_update()  # the classifier changed: every stored reward is rewritten
        >>> pipeline.reward(env.observe(torch.tensor([[3.0, 3.0]]))).shape
        torch.Size([1])
    """

    def __init__(
        self,
        transforms: Sequence[Transform],
        learners: Mapping[str, RewardLearner] | None = None,
        *,
        placement: str = "refresh",
        replay_buffer: ReplayBuffer | None = None,
        model: nn.Module | None = None,
    ) -> None:
        if placement not in PLACEMENTS:
            raise ValueError(f"placement must be one of {list(PLACEMENTS)}, got {placement!r}.")
        self.transforms = list(transforms)
        self.learners = dict(learners or {})
        for name, learner in self.learners.items():
            if not isinstance(learner, RewardLearner):
                raise TypeError(f"learners[{name!r}] must be a RewardLearner, got {type(learner).__name__}.")
        if self.transforms and placement != "collector" and replay_buffer is None:
            raise ValueError(f"placement={placement!r} needs the replay_buffer it labels.")
        if placement == "refresh":
            _check_learned_reward_first(self.transforms, "placement='refresh'")
        check_no_prefetch(replay_buffer, "RewardPipeline")
        self.placement = placement
        self.replay_buffer = replay_buffer
        self.model = model
        self.timings: dict[str, float] = defaultdict(float)
        self._changed = False  # whether a model changed in the last step()
        self._batch_learners = [lr for lr in self.learners.values() if lr.trains_per_batch]
        self._changes_when_collecting = any(getattr(t, "changes_when_collecting", False) for t in self.transforms)
        if placement == "replay_buffer":
            for t in self.transforms:  # relabel every sample; their inverses run on extend (counts count there)
                replay_buffer.append_transform(t)
        keep = KeepEnvRewardTransform()
        if placement in ("collector", "refresh") and self.transforms:
            label = _Timed(Compose(*self.transforms), self.timings, "label")
            self._postproc = lambda td: label(keep(td))
        else:
            self._postproc = keep

    # --------------------------------------------------------------------------------------------- the loop
    @property
    def postproc(self) -> Callable[[TensorDictBase], TensorDictBase]:
        """The collector's ``postproc``: keep the env reward, then label (``collector`` / ``refresh``)."""
        return self._postproc

    @property
    def labels_on_collect(self) -> bool:
        """Whether collected batches carry the learned reward (otherwise they hold the env's own)."""
        return self.placement in ("collector", "refresh") and bool(self.transforms)

    @property
    def min_states(self) -> int:
        """The fewest stored states the first :meth:`step` needs (a meta-NML meta-batch)."""
        return max([lr.min_states for lr in self.learners.values()], default=1)

    def on_sac_batch(self, sample: TensorDictBase) -> dict[str, float]:
        """Train the per-batch learners (RND's predictor) on one SAC batch; their diagnostics."""
        out: dict[str, float] = {}
        for learner in self._batch_learners:
            out.update(learner.on_batch(sample))
        return out

    def step(self, epoch: int) -> dict[str, float]:
        """The learners' epoch step (``epoch`` counts from 0); their diagnostics. Then :meth:`after_update`
        must run before the next collection so that stored rewards follow the models."""
        start = time.perf_counter()
        metrics: dict[str, float] = {}
        self._changed = bool(self._batch_learners)  # per-batch learners changed their model every update
        for learner in self.learners.values():
            diagnostics = learner.step(epoch)
            if diagnostics:
                metrics.update(diagnostics)
                self._changed = True
        self.timings["classifier_train"] += time.perf_counter() - start
        return metrics

    def after_update(self) -> None:
        """After :meth:`step`: rebuild the grid caches of rewards whose model changed; with ``refresh``, relabel
        the whole buffer when a model (or a count table) changed since the last call."""
        if self._changed:
            for t in self.transforms:
                if isinstance(t, GridRewardCache):
                    start = time.perf_counter()
                    t.refresh()
                    self.timings["label"] += time.perf_counter() - start
        if self.placement != "refresh" or not self.transforms:
            return
        if self._changed or self._changes_when_collecting:
            start = time.perf_counter()
            relabel_storage(self.replay_buffer, self.transforms)
            self.timings["label"] += time.perf_counter() - start

    def pop_timings(self) -> dict[str, float]:
        """The seconds spent labelling and training since the last call (then reset)."""
        out = dict(self.timings)
        self.timings.clear()
        return out

    # -------------------------------------------------------------------------------------------- pictures
    def reward(self, x: torch.Tensor, *, distance: torch.Tensor | None = None) -> torch.Tensor | None:
        """The reward ``[...]`` of states ``x`` ``[..., d]`` (bonuses read, counts not updated), or ``None`` when
        the pipeline has no transforms (the env's own reward). ``distance`` ``[...]``: the ground-truth goal
        distance, needed by an oracle reward. The env's own reward (``AddEnvRewardTransform``) is not a function
        of the state and is left out."""
        if not self.transforms:
            return None
        total = torch.zeros(x.shape[:-1])
        for t in self.transforms:
            if isinstance(t, AddEnvRewardTransform):
                continue
            if isinstance(t, OracleDistanceRewardTransform):
                if distance is None:
                    raise ValueError("the oracle reward is a function of the goal distance: pass distance=.")
                total = total + t.reward_from_distance(distance).reshape(total.shape)
            elif isinstance(t, StateRewardTransform):
                total = total + t.reward(x)[..., 0]
            else:
                raise TypeError(f"{type(t).__name__} has no reward of a state.")
        return total

    # --------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """``{"classifier": model state or None, "learners": {name: state}, "reward_transforms": [state]}``
        (the checkpoint keys of the training script)."""
        return {
            "classifier": self.model.state_dict() if self.model is not None else None,
            "learners": {name: learner.state_dict() for name, learner in self.learners.items()},
            "reward_transforms": [t.state_dict() for t in self.transforms],
        }

    def load_state_dict(self, state: Mapping) -> None:
        if len(state["reward_transforms"]) != len(self.transforms):
            raise ValueError(
                f"the state holds {len(state['reward_transforms'])} reward transforms, this pipeline "
                f"{len(self.transforms)}: load it into a pipeline built from the same config."
            )
        missing = sorted(set(self.learners) - set(state["learners"]))
        if missing:
            raise ValueError(f"the state has no learner state for {missing}.")
        if self.model is not None:  # weights, optimizer state and e.g. meta-NML's context (its extra state)
            self.model.load_state_dict(state["classifier"])
        for name, learner in self.learners.items():
            learner.load_state_dict(state["learners"][name])
        for t, t_state in zip(self.transforms, state["reward_transforms"]):
            t.load_state_dict(t_state)
