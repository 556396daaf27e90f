"""Builders for the MURAL training script (TorchRL sota style): envs, classifier, reward, SAC agent, buffer, logger.

Everything that a second script (PPO, another env) could reuse lives in the package; this file only wires configs.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import LossModule, SACLoss, SoftUpdate
from torchrl.record.loggers import get_logger

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.envs import PointMazeTask
from torchrl_mural.modules import EncodedMLP, FourierFeatures
from torchrl_mural.nml import MetaNML, MLEClassifier, NaiveCNML, SuccessClassifier, TabularCNML
from torchrl_mural.nml.mle import make_mlp
from torchrl_mural.objectives import DynamicalDistance, DynamicalDistanceLoss, LeanSACLoss, LeanSoftUpdate
from torchrl_mural.training import PLACEMENTS, ClassifierTrainer, DistanceTrainer, RewardPipeline, RNDTrainer
from torchrl_mural.transforms import (
    AddEnvRewardTransform,
    ClassifierRewardTransform,
    CountBonusTransform,
    GoalDistanceRewardTransform,
    GridRewardCache,
    MetaNMLRewardTransform,
    OracleDistanceRewardTransform,
    RNDBonusTransform,
)


# ----------------------------------------------------------------------------------------------------------- envs
def make_task(cfg: DictConfig):
    """The goal task of ``cfg.env``: a :class:`~torchrl_mural.envs.PointMazeTask` (``kind: point_maze``) or a
    :class:`~torchrl_mural.envs.tasks.GoalTask` (``kind: task``); both build envs, success examples, the goal
    state and (mazes) pictures."""
    env_cfg = cfg.env
    if env_cfg.kind == "point_maze":
        return PointMazeTask(
            env_cfg.layout,
            shuffled_grid=env_cfg.shuffled_grid,
            shuffle_seed=env_cfg.shuffle_seed,
            hidden_rewards=env_cfg.hidden_rewards,
            max_episode_steps=env_cfg.max_episode_steps,
            goal_example_radius=env_cfg.get("goal_example_radius"),
        )
    if env_cfg.kind == "task":
        from torchrl_mural.envs.tasks import get_task

        return get_task(env_cfg.task)
    raise ValueError(f"Unknown env.kind {env_cfg.kind!r}; available: ['point_maze', 'task'].")


def make_env(cfg: DictConfig, *, batch_size: int, seed: int, task=None) -> EnvBase:
    """The env of ``cfg.env`` with ``batch_size`` copies stepping as one batch."""
    task = task if task is not None else make_task(cfg)
    return task.make_env(batch_size, seed=seed, device=cfg.device)


# -------------------------------------------------------------------------------------------------------- config
def _given_keys(overrides: list[str] | None) -> set[str]:
    if overrides is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            overrides = list(HydraConfig.get().overrides.task)
        except ValueError:  # no Hydra run (e.g. compose in a test)
            overrides = []
    return {o.lstrip("+~").split("=", 1)[0] for o in overrides}


def _merge_classifier_block(cfg: DictConfig, block, given: set[str]) -> None:
    if block:
        kept = {k: v for k, v in block.items() if f"classifier.{k}" not in given}
        cfg.classifier = OmegaConf.merge(cfg.classifier, kept)


def resolve_config(cfg: DictConfig, overrides: list[str] | None = None) -> DictConfig:
    """The run's config with the per-classifier blocks merged into ``cfg.classifier``, in this order:

    1. ``classifier_by_name.<classifier name>``: a preset's values for that classifier only (e.g. the smoke
       preset's tiny meta-NML pools, which no other classifier takes);
    2. with ``apply_env_paper`` (preset=paper), ``env.paper.<classifier name>`` (:func:`apply_env_paper`).

    Keys set on the command line (``overrides``; by default Hydra's task overrides) still win.
    """
    given = _given_keys(overrides)
    _merge_classifier_block(cfg, (cfg.get("classifier_by_name") or {}).get(cfg.classifier.name), given)
    cfg = apply_env_paper(cfg, overrides=sorted(given))
    # The "auto" settings become values here, so the run logs what it ran with.
    if cfg.baseline.get("reward_cache") == "auto":
        cfg.baseline.reward_cache = reward_cache_bins(cfg)
    if cfg.classifier.get("adaptation_mode") == "auto":
        cfg.classifier.adaptation_mode = meta_nml_adaptation_mode(cfg)
    return cfg


AUTO_CACHE_BINS = 64  # the grid of baseline.reward_cache=auto: 65 x 65 nodes over a 2-D maze


def reward_cache_bins(cfg: DictConfig) -> int | None:
    """``baseline.reward_cache`` as a bin count, or ``None`` for no grid cache.

    ``"auto"``: :data:`AUTO_CACHE_BINS` for a learned reward on the 2-D point mazes (``env.kind: point_maze``), none
    elsewhere (a grid over a MuJoCo task's state has too many nodes to be cheaper than labelling the buffer).
    """
    bins = cfg.baseline.get("reward_cache")
    if bins == "auto":
        learned = cfg.baseline.get("reward") in ("classifier", "distance")
        return AUTO_CACHE_BINS if learned and cfg.env.get("kind") == "point_maze" else None
    if bins is None:
        return None
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"baseline.reward_cache must be 'auto', null or a number of bins >= 1, got {bins!r}.")
    return bins


def meta_nml_adaptation_mode(cfg: DictConfig) -> str:
    """``classifier.adaptation_mode``, with ``"auto"`` read as ``"kernel"`` when the reward is grid-cached and
    ``"shared"`` otherwise: kernel-drawn labels cost ~6x the shared draw's, affordable for a grid's few thousand
    nodes after each fit but not for relabelling a whole buffer (docs/deviations.md)."""
    mode = cfg.classifier.get("adaptation_mode", "shared")
    if mode != "auto":
        return mode
    return "kernel" if reward_cache_bins(cfg) else "shared"


def apply_env_paper(cfg: DictConfig, overrides: list[str] | None = None) -> DictConfig:
    """With ``apply_env_paper`` (preset=paper), merge ``env.paper.<classifier name>`` into ``cfg.classifier``.

    The appendix tunes hyper-parameters per env *and* method (Tables 4-10); a preset cannot know which classifier
    the baseline picked, so the env file holds one block per classifier name and this merges the chosen one.
    Keys set on the command line (``overrides``; by default Hydra's task overrides) still win.
    """
    if cfg.get("apply_env_paper", False):
        _merge_classifier_block(cfg, cfg.env.get("paper", {}).get(cfg.classifier.name, None), _given_keys(overrides))
    return cfg


# ---------------------------------------------------------------------------------------------------- classifier
# The classifier group holds three kinds of keys: the trainer's schedule (ClassifierTrainer), keys this file
# turns into objects (an input encoding, a grid), and the constructor's keyword arguments. Each is read by one
# reader only; any other key is an error that names it (never silently dropped).
REQUIRED_SCHEDULE_KEYS = ("every_epochs", "fit_steps", "initial_fit_steps", "negatives_per_fit")
SCHEDULE_KEYS = REQUIRED_SCHEDULE_KEYS + (
    "negatives_cell_size",
    "negatives_cap_quantile",
)  # the last two optional (older configs lack them)
DISTANCE_KEYS = ("lr", "batch_size", "train_every", "steps_per_train")  # DistanceTrainer's schedule
BUILDER_KEYS = {
    "meta_nml": ("encoding", "fourier"),
    "mle": (),
    "tabular": ("bins",),
    "naive_cnml": ("hidden_sizes",),
    "dynamical_distance": ("hidden_sizes",) + DISTANCE_KEYS,
    "none": (),
}
REWARD_MODELS = {  # classifier.name -> the class whose constructor takes the remaining keys
    "meta_nml": MetaNML,
    "mle": MLEClassifier,
    "tabular": None,
    "naive_cnml": NaiveCNML,
    "dynamical_distance": None,
    "none": None,
}
SUCCESS_CLASSIFIERS = ("meta_nml", "mle", "tabular", "naive_cnml")


def _constructor_options(options: dict) -> dict:
    """The classifier group's constructor keywords: everything but the name, schedule and builder keys; an
    unknown key is a ``ValueError`` naming it and the keys that class accepts."""
    name = options["name"]
    schedule = SCHEDULE_KEYS if name in SUCCESS_CLASSIFIERS else ()
    rest = {k: v for k, v in options.items() if k != "name" and k not in schedule and k not in BUILDER_KEYS[name]}
    cls = REWARD_MODELS[name]
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "in_features", "model"} if cls else set()
    unknown = sorted(set(rest) - accepted)
    if unknown:
        known = sorted(accepted | set(schedule) | set(BUILDER_KEYS[name]))
        raise ValueError(
            f"classifier={name} does not take the key(s) {unknown} (classifier.{unknown[0]}); its keys are {known}."
        )
    return rest


def make_reward_model(cfg: DictConfig, env: EnvBase) -> nn.Module | None:
    """The reward model of ``cfg.classifier``: a success classifier, a dynamical distance (DDL) or ``None``
    (``classifier=none``: the env's own reward)."""
    options = OmegaConf.to_container(cfg.classifier, resolve=True)
    name = options.get("name")
    if name not in REWARD_MODELS:
        raise ValueError(f"Unknown classifier.name {name!r}; available: {list(REWARD_MODELS)}.")
    if "hidden_sizes" in options:
        options["hidden_sizes"] = tuple(options["hidden_sizes"])
    kwargs = _constructor_options(options)
    in_features = classifier_in_features(cfg, env)
    if name == "none":
        return None
    if name == "dynamical_distance":
        return DynamicalDistance(in_features, hidden_sizes=options["hidden_sizes"])
    if name == "meta_nml":
        kwargs["adaptation_mode"] = meta_nml_adaptation_mode(cfg)
        return MetaNML(in_features, input_encoder=make_classifier_encoder(options, in_features), **kwargs)
    if name == "mle":
        return MLEClassifier(in_features, **kwargs)
    if name == "tabular":
        low, high = _state_box(cfg, env, need="the tabular classifier")
        return TabularCNML(discretizer=GridDiscretizer(low, high, int(options["bins"])))
    return NaiveCNML(make_mlp(in_features, options["hidden_sizes"], 2), in_features, **kwargs)


def make_classifier(cfg: DictConfig, env: EnvBase) -> SuccessClassifier:
    """The success classifier of ``cfg.classifier`` (one of :data:`SUCCESS_CLASSIFIERS`)."""
    if cfg.classifier.name not in SUCCESS_CLASSIFIERS:
        raise ValueError(
            f"classifier={cfg.classifier.name} is not a success classifier (one of {list(SUCCESS_CLASSIFIERS)}); "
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


def _state_box(cfg: DictConfig, env: EnvBase, need: str = "the count bonus") -> tuple[torch.Tensor, torch.Tensor]:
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
    if kind == "classifier" and not (isinstance(model, nn.Module) and hasattr(model, "p_success")):
        raise ValueError(
            f"baseline={name} rewards success-classifier scores, but classifier={clf} is not a success classifier; "
            f"use one of {list(SUCCESS_CLASSIFIERS)}."
        )
    if kind == "distance" and not isinstance(model, DynamicalDistance):
        raise ValueError(f"baseline={name} needs classifier=dynamical_distance, got classifier={clf}.")
    if kind in ("env", "oracle") and model is not None:
        raise ValueError(
            f"baseline={name} trains on the env's own {'reward' if kind == 'env' else 'goal distance'}: use "
            f"classifier=none, got classifier={clf}."
        )


def make_reward_transforms(cfg: DictConfig, model, env: EnvBase, goal_state: torch.Tensor | None = None) -> list:
    """The reward transforms of ``cfg.baseline``, in order: the learned reward (which overwrites
    ``("next", "reward")``), then the exploration bonuses that add to it. Empty for ``baseline.reward=env``."""
    base = cfg.baseline
    check_reward_model(cfg, model)
    keys = list(cfg.env.classifier_keys)
    transforms = []
    if base.reward == "classifier":
        kwargs = dict(
            in_keys=keys,
            out_keys=["reward"],
            reward_type=base.reward_type,
            score=base.score,
            scale=base.reward_scale,
            shift=base.get("reward_shift", 0.0),
        )
        cls = MetaNMLRewardTransform if isinstance(model, MetaNML) else ClassifierRewardTransform
        transforms.append(cls(model, **kwargs))
    elif base.reward == "distance":
        if goal_state is None:
            raise ValueError("baseline.reward=distance needs the goal state.")
        transforms.append(
            GoalDistanceRewardTransform(model, goal_state, in_keys=keys, score=base.score, scale=base.reward_scale)
        )
    elif base.reward == "oracle":  # privileged: the env's ground-truth goal distance (diagnosis only)
        distance_key = cfg.env.get("distance_key", "maze_distance")
        transforms.append(OracleDistanceRewardTransform(distance_key=distance_key, scale=base.reward_scale))
    elif base.reward != "env":
        raise ValueError(f"baseline.reward must be 'classifier', 'distance', 'oracle' or 'env', got {base.reward!r}.")
    cache_bins = reward_cache_bins(cfg)
    if cache_bins:  # the learned reward read from a grid rebuilt after each model update (low-d states only)
        if base.reward not in ("classifier", "distance"):
            raise ValueError(f"baseline.reward_cache needs a learned reward, got baseline.reward={base.reward}.")
        low, high = _state_box(cfg, env, need="baseline.reward_cache")
        transforms[0] = GridRewardCache(transforms[0], low, high, bins=cache_bins)
    if base.get("count_bonus"):
        cb = base.count_bonus
        low, high = _state_box(cfg, env)
        transforms.append(
            CountBonusTransform(low, high, bins=int(cb.bins), power=cb.power, scale=cb.scale, in_keys=keys)
        )
    if base.get("rnd"):
        rnd = base.rnd
        d = classifier_in_features(cfg, env)
        target = make_mlp(d, tuple(rnd.hidden_sizes), int(rnd.out_features))
        with torch.no_grad():  # the authors redraw every target weight and bias from N(0, 0.1)
            for p in target.parameters():
                p.normal_(0.0, rnd.target_init_std)
        predictor = make_mlp(d, tuple(rnd.hidden_sizes), int(rnd.out_features))
        transforms.append(RNDBonusTransform(target, predictor, in_keys=keys, scale=rnd.scale, score=base.score))
    if transforms and cfg.env.get("add_env_reward", False):
        # The env's own reward (e.g. hidden sparse rewards, appendix A.5.2) is paid on top of the learned one, as
        # the authors' VICE adds r_env; their released maze kwargs never passed it on (mural-original-notes §7).
        transforms.append(AddEnvRewardTransform())
    return transforms


def make_reward_learners(
    cfg: DictConfig, model, transforms: list, replay_buffer, success_examples, heldout_examples=None
) -> dict:
    """What trains the reward models, by name (:class:`~torchrl_mural.training.RewardLearner`)."""
    learners = {}
    schedule = cfg.classifier
    if isinstance(model, DynamicalDistance):
        learners["distance"] = DistanceTrainer(
            DynamicalDistanceLoss(model),
            replay_buffer,
            frames_per_epoch=cfg.collector.frames_per_batch,
            train_every=schedule.train_every,
            steps_per_train=schedule.steps_per_train,
            batch_size=schedule.batch_size,
            max_gap=cfg.env.max_episode_steps,
            lr=schedule.lr,
            in_keys=list(cfg.env.classifier_keys),
        )
    elif model is not None:
        missing = [k for k in REQUIRED_SCHEDULE_KEYS if k not in schedule]
        if missing:
            raise ValueError(f"classifier config {schedule.name!r} lacks the schedule keys {missing}.")
        learners["classifier"] = ClassifierTrainer(
            model,
            success_examples,
            replay_buffer,
            in_keys=list(cfg.env.classifier_keys),
            every_epochs=schedule.every_epochs,
            fit_steps=schedule.fit_steps,
            initial_fit_steps=schedule.initial_fit_steps,
            negatives_per_fit=schedule.negatives_per_fit,
            negatives_cell_size=schedule.get("negatives_cell_size", None),
            negatives_cap_quantile=schedule.get("negatives_cap_quantile", 0.5),
            heldout_examples=heldout_examples,
        )
    for t in transforms:
        if isinstance(t, RNDBonusTransform):
            learners["rnd"] = RNDTrainer(t, lr=cfg.baseline.rnd.lr)
    return learners


def make_reward_pipeline(
    cfg: DictConfig, env: EnvBase, task, replay_buffer, success_examples, heldout_examples=None
) -> RewardPipeline:
    """The run's learned reward: model, transforms, learners and ``baseline.reward_placement`` in one object.
    ``heldout_examples``: goal examples never trained on, scored after each fit (``p_success_goal_heldout``)."""
    model = make_reward_model(cfg, env)
    if model is not None:
        model = model.to(cfg.device)
    goal_state = task.goal_state().to(cfg.device)
    transforms = [t.to(cfg.device) for t in make_reward_transforms(cfg, model, env, goal_state=goal_state)]
    learners = make_reward_learners(cfg, model, transforms, replay_buffer, success_examples, heldout_examples)
    placement = cfg.baseline.reward_placement
    if placement not in PLACEMENTS:
        raise ValueError(f"baseline.reward_placement must be one of {list(PLACEMENTS)}, got {placement!r}.")
    return RewardPipeline(transforms, learners, placement=placement, replay_buffer=replay_buffer, model=model)


# --------------------------------------------------------------------------------------------------------- agent
def make_encoder(cfg: DictConfig, in_features: int) -> nn.Module | None:
    """The observation encoding of ``cfg.network.encoding`` (``none`` or ``fourier``), or ``None``."""
    kind = cfg.network.get("encoding", "none")
    if kind in (None, "none"):
        return None
    if kind == "fourier":
        options = dict(OmegaConf.to_container(cfg.network.fourier, resolve=True))
        num_features = options.pop("num_features")
        return FourierFeatures(in_features, num_features, **options)
    raise ValueError(f"network.encoding must be 'none' or 'fourier', got {kind!r}.")


def _mlp(cfg: DictConfig, out_features: int, *, norm: bool) -> MLP:
    """A lazy MLP (its input width is read on the first batch: the weights are drawn in the same order as before
    the encodings existed, so ``encoding=none`` runs repeat bit for bit)."""
    hidden = list(cfg.network.hidden_sizes)
    kwargs = {"norm_class": nn.LayerNorm, "norm_kwargs": [{"normalized_shape": h} for h in hidden]} if norm else {}
    return MLP(num_cells=hidden, out_features=out_features, activation_class=nn.ReLU, **kwargs)


def make_sac_agent(cfg: DictConfig, env: EnvBase) -> tuple[ProbabilisticActor, ValueOperator]:
    """Tanh-Gaussian actor and Q network (``cfg.network.hidden_sizes``, ReLU), initialised on a fake batch.

    ``network.encoding=fourier`` prepends the same (seeded) Fourier features of the observation to both networks'
    inputs (the action is not encoded); ``network.critic_layer_norm`` adds LayerNorm after each hidden layer of Q.
    """
    action_spec = env.action_spec_unbatched
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor_encoder, critic_encoder = make_encoder(cfg, obs_dim), make_encoder(cfg, obs_dim)
    actor_mlp = _mlp(cfg, 2 * action_spec.shape[-1], norm=False)
    critic_mlp = _mlp(cfg, 1, norm=bool(cfg.network.get("critic_layer_norm", False)))
    actor_net = nn.Sequential(
        *([actor_encoder] if actor_encoder is not None else []),
        actor_mlp,
        NormalParamExtractor(scale_mapping="biased_softplus_1.0"),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=action_spec,
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )
    q_net = critic_mlp if critic_encoder is None else EncodedMLP(critic_encoder, critic_mlp)
    qvalue = ValueOperator(q_net, in_keys=["observation", "action"])
    actor, qvalue = actor.to(env.device), qvalue.to(env.device)
    fake = env.fake_tensordict()
    with torch.no_grad():
        actor(fake)
        qvalue(fake)
    return actor, qvalue


def make_loss(cfg: DictConfig, actor, qvalue, **loss_kwargs) -> tuple[LossModule, object]:
    """The SAC loss of ``optim.loss`` and its target-network update: TorchRL's ``SACLoss`` (two Q nets, l2, target
    Q nets only) with ``SoftUpdate`` (``sac``), or :class:`~torchrl_mural.objectives.LeanSACLoss` with its
    :class:`~torchrl_mural.objectives.LeanSoftUpdate` (``lean_sac``: the same losses, the Q ensemble as stacked
    weights); ``loss_kwargs`` go to ``SACLoss`` (e.g. ``deactivate_vmap=True``)."""
    kind = cfg.optim.get("loss", "sac")
    if kind == "lean_sac":
        if loss_kwargs:
            raise ValueError(f"optim.loss=lean_sac takes no SACLoss options, got {sorted(loss_kwargs)}.")
        loss = LeanSACLoss(
            actor,
            qvalue,
            gamma=cfg.optim.gamma,
            alpha_init=cfg.optim.alpha_init,
            target_entropy=cfg.optim.get("target_entropy", "auto"),
        )
        return loss, LeanSoftUpdate(loss, tau=cfg.optim.tau)
    if kind != "sac":
        raise ValueError(f"optim.loss must be 'sac' or 'lean_sac', got {kind!r}.")
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        delay_actor=False,
        delay_qvalue=True,
        alpha_init=cfg.optim.alpha_init,
        target_entropy=cfg.optim.get("target_entropy", "auto"),
        **loss_kwargs,
    )
    loss.make_value_estimator(gamma=cfg.optim.gamma)
    return loss, SoftUpdate(loss, tau=cfg.optim.tau)


def make_optimizer(cfg: DictConfig, loss: LossModule) -> torch.optim.Optimizer:
    """One Adam over actor, critics and the entropy temperature (all at ``cfg.optim.lr``). ``optim.fused=true``
    takes torch's fused kernel: ~6 % faster SAC steps here (benchmarks/bench_epoch.py), with smoke-run losses that
    differ in the 8th digit from torch's default CPU Adam (one tensor at a time; ``foreach=True`` gives the same
    numbers at the same speed here; docs/results.md, "Epoch cost"), so it is off by default and committed runs
    re-run to identical rows. A resumed run keeps the setting saved in its checkpoint."""
    fused = cfg.optim.get("fused", False)
    if not isinstance(fused, bool):
        raise ValueError(f"optim.fused must be true or false, got {fused!r}.")
    if isinstance(loss, LeanSACLoss):
        params = [
            {"params": list(loss.actor_network.parameters())},
            {"params": list(loss.qvalue.parameters())},
            {"params": [loss.log_alpha]},
        ]
    else:
        params = [
            {"params": list(loss.actor_network_params.flatten_keys().values())},
            {"params": list(loss.qvalue_network_params.flatten_keys().values())},
            {"params": [loss.log_alpha]},
        ]
    return torch.optim.Adam(params, lr=cfg.optim.lr, fused=fused)


def make_replay_buffer(cfg: DictConfig, transforms=()) -> TensorDictReplayBuffer:
    """Uniform buffer over a lazy tensor storage; sampling runs in the main thread (no prefetch) so that a
    relabelling transform always uses the current classifier. ``transforms`` run in order on every sample (and
    their inverses on every extend: the count bonus counts there)."""
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.replay_buffer.size, device=cfg.device), batch_size=cfg.optim.batch_size
    )
    for transform in transforms:
        rb.append_transform(transform)
    return rb


# -------------------------------------------------------------------------------------------------------- logging
def make_logger(cfg: DictConfig, run_dir: Path):
    backend = cfg.logger.backend
    if not backend:
        return None
    kwargs = {}
    if backend == "wandb":
        kwargs["wandb_kwargs"] = {
            "mode": cfg.logger.mode,
            "project": cfg.logger.project,
            "dir": str(run_dir),
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
    return get_logger(
        backend, logger_name=str(run_dir / "logs"), experiment_name=f"{cfg.baseline.name}_{cfg.env.name}", **kwargs
    )


def state_digest(module_or_state) -> str:
    """A short hash of a module's weights (or of a state dict), printed on resume so that a restart can be
    checked against its checkpoint."""
    if module_or_state is None:
        return "none"
    import hashlib

    state = module_or_state.state_dict() if isinstance(module_or_state, nn.Module) else module_or_state
    h = hashlib.sha1()

    def feed(key: str, value) -> None:  # tensors by bytes; nested extra states (optimizer, context) walked
        h.update(key.encode())
        if isinstance(value, torch.Tensor):
            h.update(value.detach().cpu().contiguous().numpy().tobytes())
        elif isinstance(value, dict):
            for k, v in sorted(value.items(), key=lambda kv: str(kv[0])):
                feed(f"{key}.{k}", v)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                feed(f"{key}[{i}]", v)
        else:
            h.update(repr(value).encode())

    for key, value in sorted(state.items()):
        feed(key, value)
    return h.hexdigest()[:12]


def buffer_digest(replay_buffer) -> str:
    """A short hash of every stored transition's tensors (printed on resume, compared with the checkpoint's)."""
    n = len(replay_buffer)
    if n == 0:
        return "empty"
    stored = replay_buffer.storage[:n].exclude("index")
    return state_digest({"/".join(k) if isinstance(k, tuple) else k: v for k, v in stored.items(True, True)})


def flat_hparams(cfg: DictConfig) -> dict:
    """The config as ``{"a.b": scalar}``: tensorboard's hparams take only scalars and strings."""
    out = {}

    def walk(prefix: str, node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}.{key}" if prefix else str(key), value)
        else:
            out[prefix] = node if isinstance(node, (int, float, str, bool)) else str(node)

    walk("", OmegaConf.to_container(cfg, resolve=True))
    return out


def log_metrics(logger, metrics: dict, step: int) -> None:
    if logger is None:
        return
    for key, value in metrics.items():
        logger.log_scalar(key, value, step=step)


def log_image(logger, path: Path, step: int) -> None:
    """Pictures go to the run folder always, and to wandb as images when that backend is used."""
    if logger is not None and type(logger).__name__ == "WandbLogger":
        import wandb

        logger.experiment.log({"pictures": wandb.Image(str(path))}, step=step)
