"""Fitting a success classifier during RL: positives from success examples, negatives from the replay buffer."""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer

from torchrl_mural.data.features import gather_features
from torchrl_mural.data.cell_sampling import capped_cell_indices
from torchrl_mural.nml.base import SuccessClassifier, check_features
from torchrl_mural.training.reward_learners import RewardLearner, check_no_prefetch

__all__ = ["ClassifierTrainer", "gather_features"]  # gather_features: re-exported from torchrl_mural.data


class ClassifierTrainer(RewardLearner):
    """Refits a success classifier every ``every_epochs`` epochs on success examples and visited states.

    Positives are the success examples; negatives are states drawn uniformly with replacement from the replay buffer
    (the authors' ``_sample_negatives``: the whole history, initial random steps included). Whatever the
    classifier, it is fitted through its ``fit(positives, negatives, ...)``; ``fit_steps`` (and
    ``initial_fit_steps`` on the first fit: the authors run 10 meta-epochs = 160 updates at RL epoch 0, then 1 = 16
    per epoch) is passed when the classifier's ``fit`` takes it (MetaNML, MLEClassifier), so exact classifiers such
    as :class:`~torchrl_mural.nml.TabularCNML` simply refit their counts. Weights and optimizer state persist (warm
    start, appendix A.2.3).

    Args:
        classifier (SuccessClassifier): the classifier to train.
        success_examples (Tensor): ``[n, d]`` positives in the classifier's input space.
        replay_buffer (ReplayBuffer): where visited states are read (storage directly: no sampling transform runs).

    Keyword Args:
        in_keys (sequence of NestedKey): keys concatenated into the classifier input. Defaults to ``["observation"]``.
        every_epochs (int): fit every k epochs (k = 1 in the paper). Defaults to ``1``.
        fit_steps (int or "auto", optional): optimisation steps per fit for classifiers that take them;
            ``"auto"``: the classifier's ``default_fit_steps`` (MetaNML: one meta-epoch, 16; MLEClassifier: 2).
            Defaults to ``"auto"``.
        initial_fit_steps (int or "auto", optional): steps of the first fit; ``"auto"``: the classifier's
            ``default_initial_fit_steps`` (MetaNML: 160, the authors' 10 meta-epochs at RL epoch 0; MLEClassifier:
            1), else ``fit_steps``. Defaults to ``"auto"``.
        negatives_per_fit (int, optional): visited states drawn per fit; ``None`` uses every stored state (exact
            tabular counts). Defaults to ``4096`` (the training script's; the authors draw 1024).
        negatives_cell_size (float, optional): bin the stored states into cells of this side (in the classifier's
            input units) and draw a cell in proportion to its visit count capped at the ``negatives_cap_quantile``
            quantile of the cells' counts, then a state in it (:func:`~torchrl_mural.data.capped_cell_indices`):
            rarely visited regions keep CNML's count-proportional share of the negatives, heavily visited ones (the
            goal, once the agent sits there) stop gaining it, so the goal keeps its reward while the agent stays —
            a deviation from the paper for "make success stay" (docs/deviations.md). ``None`` (the paper, the
            authors): uniform over the stored states. Needs ``negatives_per_fit``.
        negatives_cap_quantile (float): the cap's quantile in [0, 1] with ``negatives_cell_size`` (0: every
            occupied cell equally often; 1: the uniform draw). Defaults to ``0.5``.
        diagnostic_points (int): points of each class scored after a fit for the logs. Defaults to ``256``.
        min_states (int, optional): fewest stored states a fit accepts; defaults to the classifier's
            ``adaptation_batch_size`` (a meta-NML meta-batch) when it has one, else 1.
        heldout_examples (Tensor, optional): ``[m, d]`` success states *not* trained on (e.g. spread over the whole
            success region: ``task.success_states``); their mean p_success is logged as
            ``classifier/p_success_goal_heldout``: the reward an agent at the goal actually gets (a classifier can
            score its own positives high while scoring the success region around them low). Scored
            under :func:`torch.random.fork_rng`, so the run's random stream is the same with or without them.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from tensordict import TensorDict
        >>> from torchrl_mural.nml import MLEClassifier
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({"observation": torch.randn(50, 2)}, batch_size=[50]))
        >>> trainer = ClassifierTrainer(MLEClassifier(2, hidden_sizes=(16,)), torch.randn(10, 2) + 3, rb, fit_steps=2)
        >>> sorted(trainer.step(epoch=0))
        ['classifier/p_success_goal', 'classifier/p_success_visited']
    """

    def __init__(
        self,
        classifier: SuccessClassifier,
        success_examples: torch.Tensor,
        replay_buffer: ReplayBuffer,
        *,
        in_keys: Sequence[NestedKey] = ("observation",),
        every_epochs: int = 1,
        fit_steps: int | Literal["auto"] | None = "auto",
        initial_fit_steps: int | Literal["auto"] | None = "auto",
        negatives_per_fit: int | None = 4096,
        diagnostic_points: int = 256,
        min_states: int | None = None,
        heldout_examples: torch.Tensor | None = None,
        negatives_cell_size: float | None = None,
        negatives_cap_quantile: float = 0.5,
    ) -> None:
        if every_epochs < 1:
            raise ValueError(f"every_epochs must be >= 1, got {every_epochs}.")
        if negatives_per_fit is not None and negatives_per_fit < 1:
            raise ValueError(f"negatives_per_fit must be >= 1 or None, got {negatives_per_fit}.")
        if negatives_cell_size is not None:
            if not float(negatives_cell_size) > 0:
                raise ValueError(f"negatives_cell_size must be > 0 or None, got {negatives_cell_size}.")
            if negatives_per_fit is None:
                raise ValueError("negatives_cell_size needs negatives_per_fit (None already uses every stored state).")
        if not 0.0 <= float(negatives_cap_quantile) <= 1.0:
            raise ValueError(f"negatives_cap_quantile must be in [0, 1], got {negatives_cap_quantile}.")
        if fit_steps == "auto":
            fit_steps = getattr(classifier, "default_fit_steps", None)
        if initial_fit_steps == "auto":
            initial_fit_steps = getattr(classifier, "default_initial_fit_steps", None)
        for name, value in (("fit_steps", fit_steps), ("initial_fit_steps", initial_fit_steps)):
            if value is not None and (isinstance(value, (bool, str)) or value < 1):
                raise ValueError(f"{name} must be >= 1, 'auto' or None, got {value!r}.")
        self.classifier = classifier
        in_features = getattr(classifier, "in_features", None) or success_examples.shape[-1]
        self.success_examples = check_features(success_examples, in_features, "success_examples")
        check_no_prefetch(replay_buffer, "ClassifierTrainer")
        self.replay_buffer = replay_buffer
        self.in_keys = list(in_keys)
        self.every_epochs = every_epochs
        self.fit_steps = fit_steps
        self.initial_fit_steps = initial_fit_steps if initial_fit_steps is not None else fit_steps
        self.negatives_per_fit = negatives_per_fit
        self.negatives_cell_size = None if negatives_cell_size is None else float(negatives_cell_size)
        self.negatives_cap_quantile = float(negatives_cap_quantile)
        self.diagnostic_points = diagnostic_points
        self.heldout_examples = (
            None if heldout_examples is None else check_features(heldout_examples, in_features, "heldout_examples")
        )
        self.num_fits = 0
        self.min_states = int(min_states if min_states is not None else getattr(classifier, "adaptation_batch_size", 1))
        params = inspect.signature(classifier.fit).parameters
        self._takes_steps = "num_steps" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())

    def sample_negatives(self, n: int | None) -> torch.Tensor:
        """Visited states from the replay buffer: ``n`` drawn with replacement (uniformly over the stored states, or
        over capped cells with ``negatives_cell_size``), or all of them for ``None``."""
        size = len(self.replay_buffer)
        if size == 0:
            raise RuntimeError("The replay buffer is empty: collect data before fitting the classifier.")
        if size < self.min_states:
            raise ValueError(
                f"the replay buffer holds {size} states, fewer than the {self.min_states} a fit of "
                f"{type(self.classifier).__name__} needs (its adaptation_batch_size); collect more first."
            )
        if n is not None and self.negatives_cell_size is not None:
            stored = gather_features(
                self.replay_buffer.storage[:size], self.in_keys, dtype=torch.float32, owner="ClassifierTrainer"
            )
            return stored[capped_cell_indices(stored, n, self.negatives_cell_size, self.negatives_cap_quantile)]
        index = torch.arange(size) if n is None else torch.randint(size, (n,))
        return gather_features(
            self.replay_buffer.storage[index], self.in_keys, dtype=torch.float32, owner="ClassifierTrainer"
        )

    def due(self, epoch: int) -> bool:
        return epoch % self.every_epochs == 0

    def step(self, epoch: int) -> dict[str, float] | None:
        """Fit if ``epoch`` is due; returns diagnostics (mean p_success on goal examples and visited states)."""
        if not self.due(epoch):
            return None
        negatives = self.sample_negatives(self.negatives_per_fit)
        kwargs = {}
        if self._takes_steps:
            steps = self.initial_fit_steps if self.num_fits == 0 else self.fit_steps
            if steps is not None:
                kwargs["num_steps"] = steps
        self.classifier.fit(self.success_examples, negatives, **kwargs)
        self.num_fits += 1
        k = self.diagnostic_points
        goal = self.success_examples[torch.randint(len(self.success_examples), (k,))]
        if self.negatives_cell_size is None:
            visited = negatives[torch.randint(len(negatives), (k,))]
        else:  # the states the agent visits, not the capped draw (the same meaning as without it)
            visited = gather_features(
                self.replay_buffer.storage[torch.randint(len(self.replay_buffer), (k,))],
                self.in_keys,
                dtype=torch.float32,
                owner="ClassifierTrainer",
            )
        with torch.no_grad():
            out = {
                "classifier/p_success_goal": float(self.classifier.p_success(goal).mean()),
                "classifier/p_success_visited": float(self.classifier.p_success(visited).mean()),
            }
            if self.heldout_examples is not None:
                with torch.random.fork_rng(devices=[]):  # a diagnostic: leaves the training's random stream alone
                    out["classifier/p_success_goal_heldout"] = float(
                        self.classifier.p_success(self.heldout_examples).mean()
                    )
            return out

    def state_dict(self) -> dict:
        return {"num_fits": self.num_fits, "success_examples": self.success_examples}

    def load_state_dict(self, state: dict) -> None:
        self.num_fits = int(state["num_fits"])
        self.success_examples = state["success_examples"]
