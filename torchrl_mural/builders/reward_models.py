"""The reward models a run can learn, by ``classifier.name``: one table (:data:`REWARD_MODELS`) that the training
script, the reproduce scripts and the benchmarks share, and :func:`register_reward_model` to add one.

A ``conf/classifier/<name>.yaml`` group holds three kinds of keys, each read by one reader only:

* the trainer's schedule (:class:`~torchrl_mural.training.ClassifierTrainer`: :data:`SCHEDULE_KEYS`), for success
  classifiers;
* the entry's ``builder_keys``, which its ``build`` function turns into objects (an input encoding, a grid);
* the keyword arguments of the entry's ``constructor``.

Any other key is an error that names it (never silently dropped).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable, Literal

import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from torchrl_mural.builders.config import meta_nml_adaptation_mode
from torchrl_mural.data import GridDiscretizer
from torchrl_mural.modules import FourierFeatures
from torchrl_mural.nml import MetaNML, MLEClassifier, NaiveCNML, SuccessClassifier, TabularCNML
from torchrl_mural.nml.mle import make_mlp
from torchrl_mural.objectives import DynamicalDistance

REQUIRED_SCHEDULE_KEYS = ("every_epochs", "fit_steps", "initial_fit_steps", "negatives_per_fit")
SCHEDULE_KEYS = REQUIRED_SCHEDULE_KEYS + ("negatives_cell_size", "negatives_cap_quantile")  # the last two optional
DISTANCE_KEYS = ("lr", "batch_size", "train_every", "steps_per_train")  # DistanceTrainer's schedule


@dataclass(frozen=True)
class BuildContext:
    """What a reward model's ``build`` may read besides its options: the run's config and env."""

    cfg: DictConfig
    env: EnvBase

    @property
    def in_features(self) -> int:
        """The width of the classifier's input: the ``env.classifier_keys`` observations, concatenated."""
        return classifier_in_features(self.cfg, self.env)

    def state_box(self, need: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Bounds of the classifier keys' state (``need`` names who asks, for the error)."""
        return state_box(self.cfg, self.env, need=need)


@dataclass(frozen=True)
class RewardModelEntry:
    """How the classifier group ``name`` becomes a reward model.

    Args:
        kind: ``"success"`` (a :class:`~torchrl_mural.nml.SuccessClassifier`, trained by a ClassifierTrainer on
            the :data:`SCHEDULE_KEYS`), ``"distance"`` (a dynamical distance, DDL) or ``"none"`` (no model:
            the env's own reward).
        build: ``build(kwargs, options, context) -> model``; ``kwargs`` are the group's constructor keywords (every
            key but the name, schedule and builder keys, checked against ``constructor``), ``options`` the whole
            group as a dict.
        constructor: the class whose keyword arguments ``kwargs`` are (``None``: the group takes no other keys).
        builder_keys: the keys ``build`` reads from ``options`` itself.
    """

    kind: Literal["success", "distance", "none"]
    build: Callable[[dict, dict, BuildContext], nn.Module | None]
    constructor: type | None = None
    builder_keys: tuple[str, ...] = ()

    @property
    def schedule_keys(self) -> tuple[str, ...]:
        return SCHEDULE_KEYS if self.kind == "success" else ()


REWARD_MODELS: dict[str, RewardModelEntry] = {}


def register_reward_model(name: str, entry: RewardModelEntry, *, replace: bool = False) -> RewardModelEntry:
    """Add ``entry`` to :data:`REWARD_MODELS` as ``classifier.name=<name>`` (with a ``conf/classifier/<name>.yaml``
    a run selects it as ``classifier=<name>``; docs/extending.md).

    Examples:
        >>> from torchrl_mural.builders import RewardModelEntry, register_reward_model
        >>> from torchrl_mural.nml import MLEClassifier
        >>> entry = register_reward_model(
        ...     "wide_mle", RewardModelEntry("success", lambda kw, opt, ctx: MLEClassifier(ctx.in_features, **kw),
        ...                                  constructor=MLEClassifier))
        >>> from torchrl_mural.builders import REWARD_MODELS
        >>> REWARD_MODELS.pop("wide_mle") is entry
        True
    """
    if not isinstance(entry, RewardModelEntry):
        raise TypeError(f"register_reward_model({name!r}, entry): entry must be a RewardModelEntry, got {entry!r}.")
    if entry.kind not in ("success", "distance", "none"):
        raise ValueError(
            f"register_reward_model({name!r}): kind must be 'success', 'distance' or 'none', got {entry.kind!r}."
        )
    if name in REWARD_MODELS and not replace:
        raise ValueError(f"A reward model named {name!r} is registered already; pass replace=True to replace it.")
    REWARD_MODELS[name] = entry
    return entry


def success_classifiers() -> list[str]:
    """The registered names whose model is a success classifier (what ``baseline.reward=classifier`` takes)."""
    return [name for name, entry in REWARD_MODELS.items() if entry.kind == "success"]


def _build_meta_nml(kwargs: dict, options: dict, ctx: BuildContext) -> MetaNML:
    kwargs["adaptation_mode"] = meta_nml_adaptation_mode(ctx.cfg)
    return MetaNML(ctx.in_features, input_encoder=make_classifier_encoder(options, ctx.in_features), **kwargs)


def _build_tabular(kwargs: dict, options: dict, ctx: BuildContext) -> TabularCNML:
    low, high = ctx.state_box(need="the tabular classifier")
    return TabularCNML(discretizer=GridDiscretizer(low, high, int(options["bins"])))


def _build_naive_cnml(kwargs: dict, options: dict, ctx: BuildContext) -> NaiveCNML:
    in_features = ctx.in_features
    return NaiveCNML(make_mlp(in_features, tuple(options["hidden_sizes"]), 2), in_features, **kwargs)


def _build_distance(kwargs: dict, options: dict, ctx: BuildContext) -> DynamicalDistance:
    return DynamicalDistance(ctx.in_features, hidden_sizes=tuple(options["hidden_sizes"]))


register_reward_model("meta_nml", RewardModelEntry("success", _build_meta_nml, MetaNML, ("encoding", "fourier")))
register_reward_model(
    "mle", RewardModelEntry("success", lambda kw, opt, ctx: MLEClassifier(ctx.in_features, **kw), MLEClassifier)
)
register_reward_model("tabular", RewardModelEntry("success", _build_tabular, None, ("bins",)))
register_reward_model("naive_cnml", RewardModelEntry("success", _build_naive_cnml, NaiveCNML, ("hidden_sizes",)))
register_reward_model(
    "dynamical_distance", RewardModelEntry("distance", _build_distance, None, ("hidden_sizes",) + DISTANCE_KEYS)
)
register_reward_model("none", RewardModelEntry("none", lambda kw, opt, ctx: None))


def _constructor_options(name: str, entry: RewardModelEntry, options: dict) -> dict:
    """The group's constructor keywords: everything but the name, schedule and builder keys; an unknown key is a
    ``ValueError`` naming it and the keys the group accepts."""
    reserved = {"name", *entry.schedule_keys, *entry.builder_keys}
    rest = {k: v for k, v in options.items() if k not in reserved}
    cls = entry.constructor
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "in_features", "model"} if cls else set()
    unknown = sorted(set(rest) - accepted)
    if unknown:
        known = sorted(accepted | set(entry.schedule_keys) | set(entry.builder_keys))
        raise ValueError(
            f"classifier={name} does not take the key(s) {unknown} (classifier.{unknown[0]}); its keys are {known}."
        )
    return rest


def make_reward_model(cfg: DictConfig, env: EnvBase) -> nn.Module | None:
    """The reward model of ``cfg.classifier`` (its :data:`REWARD_MODELS` entry): a success classifier, a dynamical
    distance (DDL) or ``None`` (``classifier=none``: the env's own reward)."""
    options = OmegaConf.to_container(cfg.classifier, resolve=True)
    name = options.get("name")
    if name not in REWARD_MODELS:
        raise ValueError(f"Unknown classifier.name {name!r}; available: {list(REWARD_MODELS)}.")
    if "hidden_sizes" in options:
        options["hidden_sizes"] = tuple(options["hidden_sizes"])
    entry = REWARD_MODELS[name]
    kwargs = _constructor_options(name, entry, options)
    return entry.build(kwargs, options, BuildContext(cfg, env))


def make_classifier(cfg: DictConfig, env: EnvBase) -> SuccessClassifier:
    """The success classifier of ``cfg.classifier`` (an entry of kind ``"success"``)."""
    entry = REWARD_MODELS.get(cfg.classifier.name)
    if entry is None or entry.kind != "success":
        raise ValueError(
            f"classifier={cfg.classifier.name} is not a success classifier (one of {success_classifiers()}); "
            "make_reward_model builds any reward model."
        )
    return make_reward_model(cfg, env)


def make_classifier_encoder(options: dict, in_features: int) -> nn.Module | None:
    """The fixed input encoding of ``classifier.encoding`` (``none`` | ``fourier``) for meta-NML."""
    encoding = options.get("encoding", "none")
    if encoding in (None, "none"):
        return None
    if encoding != "fourier":
        raise ValueError(f"classifier.encoding must be 'none' or 'fourier', got {encoding!r}.")
    fourier = dict(options.get("fourier") or {})
    if fourier.get("learnable"):
        raise ValueError("classifier.fourier.learnable must be false: meta-NML adapts and meta-trains the MLP only.")
    fourier.pop("learnable", None)
    return FourierFeatures(in_features, fourier.pop("num_features", 32), **fourier)


def classifier_in_features(cfg: DictConfig, env: EnvBase) -> int:
    return sum(env.observation_spec[k].shape[-1] for k in cfg.env.classifier_keys)


def state_box(cfg: DictConfig, env: EnvBase, need: str = "the count bonus") -> tuple[torch.Tensor, torch.Tensor]:
    """Bounds of the classifier keys' state (concatenated), read from the env's bounded specs."""
    lows, highs = [], []
    for key in cfg.env.classifier_keys:
        spec = env.observation_spec[key]
        if not isinstance(spec, Bounded):
            raise ValueError(f"{need} needs a bounded spec for {key!r} (a Bounded spec), got {type(spec).__name__}.")
        d = spec.shape[-1]
        lows.append(spec.space.low.reshape(-1, d)[0])
        highs.append(spec.space.high.reshape(-1, d)[0])
    return torch.cat(lows), torch.cat(highs)


def check_reward_model(cfg: DictConfig, model) -> None:
    """A clear error when the classifier group does not fit the baseline's kind of reward."""
    kind, name, clf = cfg.baseline.reward, cfg.baseline.name, cfg.classifier.name
    if kind == "classifier" and not isinstance(model, SuccessClassifier):
        raise ValueError(
            f"baseline={name} rewards success-classifier scores, but classifier={clf} is not a success classifier; "
            f"use one of {success_classifiers()}."
        )
    if kind == "distance" and not isinstance(model, DynamicalDistance):
        raise ValueError(f"baseline={name} needs classifier=dynamical_distance, got classifier={clf}.")
    if kind in ("env", "oracle") and model is not None:
        raise ValueError(
            f"baseline={name} trains on the env's own {'reward' if kind == 'env' else 'goal distance'}: use "
            f"classifier=none, got classifier={clf}."
        )
