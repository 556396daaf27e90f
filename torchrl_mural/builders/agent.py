"""The SAC agent of a run, from ``cfg.network`` and ``cfg.optim``: actor and Q networks, the loss and its target
update, the optimizer, and the replay buffer."""

from __future__ import annotations

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import CrossQLoss, LossModule, SACLoss, SoftUpdate

from torchrl_mural.builders.config import sac_loss_kind, task_learner_value
from torchrl_mural.modules import EncodedMLP, FourierFeatures, batch_renorm_mlp
from torchrl_mural.objectives import LeanSACLoss, LeanSoftUpdate


def make_encoder(cfg: DictConfig, in_features: int) -> nn.Module | None:
    """The observation encoding of ``cfg.network.encoding`` (``none`` or ``fourier``), or ``None``."""
    kind = cfg.network.get("encoding", "none")
    if kind in (None, "none"):
        return None
    if kind == "fourier":
        options = dict(OmegaConf.to_container(cfg.network.fourier, resolve=True))
        num_features = options.pop("num_features")
        if options.get("sigma") == "auto":  # as resolve_config, for a config composed without it
            options["sigma"] = task_learner_value(cfg, "fourier_sigma")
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
    if sac_loss_kind(cfg) == "crossq":
        critic_in = (critic_encoder.out_features if critic_encoder is not None else obs_dim) + action_spec.shape[-1]
        critic_mlp = _crossq_critic(cfg, critic_in)
        critic_encoder = critic_encoder if critic_encoder is not None else nn.Identity()  # EncodedMLP joins (s, a)
    else:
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
        qvalue.eval()  # a batch-renormalised critic must not learn statistics from the fake batch
        qvalue(fake)
        qvalue.train()
    return actor, qvalue


def _crossq_critic(cfg: DictConfig, in_features: int) -> nn.Sequential:
    """The critic body of ``optim.loss=crossq`` (:func:`~torchrl_mural.modules.batch_renorm_mlp`)."""
    if cfg.network.get("critic_layer_norm", False):
        raise ValueError(
            "optim.loss=crossq normalises the critic with batch renormalisation; "
            "network.critic_layer_norm=true is for optim.loss=sac."
        )
    options = _crossq_options(cfg)
    return batch_renorm_mlp(
        in_features,
        list(cfg.network.hidden_sizes),
        1,
        momentum=options["batch_renorm_momentum"],
        warmup_steps=options["batch_renorm_warmup"],
    )


def _crossq_options(cfg: DictConfig) -> dict:
    options = dict(OmegaConf.to_container(cfg.optim.get("crossq") or {}, resolve=True))
    expected = {"batch_renorm_momentum", "batch_renorm_warmup", "policy_delay", "adam_beta1"}
    if set(options) != expected:
        raise ValueError(f"optim.crossq must hold exactly {sorted(expected)}, got {sorted(options)}.")
    return options


def policy_delay(cfg: DictConfig) -> int:
    """Critic updates per actor and temperature update: ``optim.crossq.policy_delay`` with ``optim.loss=crossq``
    (CrossQ's 3), else 1 (SAC updates all three every step).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> policy_delay(OmegaConf.create({"optim": {"loss": "lean_sac"}}))
        1
    """
    if sac_loss_kind(cfg) != "crossq":
        return 1
    delay = _crossq_options(cfg)["policy_delay"]
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
        raise ValueError(f"optim.crossq.policy_delay must be an int >= 1, got {delay!r}.")
    return delay


def make_loss(cfg: DictConfig, actor, qvalue, **loss_kwargs) -> tuple[LossModule, object | None]:
    """The SAC loss of ``optim.loss`` and its target-network update: TorchRL's ``SACLoss`` (two Q nets, l2, target
    Q nets only) with ``SoftUpdate`` (``sac``), or :class:`~torchrl_mural.objectives.LeanSACLoss` with its
    :class:`~torchrl_mural.objectives.LeanSoftUpdate` (``lean_sac``: the same losses, the Q ensemble as stacked
    weights; ``auto``: :func:`~torchrl_mural.builders.sac_loss_kind`), or TorchRL's ``CrossQLoss`` and no target
    update (``crossq``: a batch-renormalised critic from :func:`make_sac_agent`); ``loss_kwargs`` go to
    ``SACLoss`` (e.g. ``deactivate_vmap=True``)."""
    kind = sac_loss_kind(cfg)
    if kind == "crossq":  # no target network: the joined batch's statistics stand in for it (Bhatt et al., 2024)
        if loss_kwargs:
            raise ValueError(f"optim.loss=crossq takes no SACLoss options, got {sorted(loss_kwargs)}.")
        loss = CrossQLoss(
            actor,
            qvalue,
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=cfg.optim.alpha_init,
            target_entropy=cfg.optim.get("target_entropy", "auto"),
        )
        loss.make_value_estimator(gamma=cfg.optim.gamma)
        return loss, None
    if kind == "lean_sac":
        if cfg.network.get("critic_layer_norm"):
            raise ValueError(
                "optim.loss=lean_sac stacks critics of nn.Linear and nn.ReLU layers only; with "
                "network.critic_layer_norm=true use optim.loss=sac (TorchRL's SACLoss)."
            )
        if loss_kwargs:
            raise ValueError(f"optim.loss=lean_sac takes no SACLoss options, got {sorted(loss_kwargs)}.")
        loss = LeanSACLoss(
            actor,
            qvalue,
            gamma=cfg.optim.gamma,
            alpha_init=cfg.optim.alpha_init,
            target_entropy=cfg.optim.get("target_entropy", "auto"),
            resample_members=not cfg.optim.get("lean_twin_critics", False),  # true only to replay the old runs
        )
        return loss, LeanSoftUpdate(loss, tau=cfg.optim.tau)
    if kind != "sac":
        raise ValueError(f"optim.loss must be 'auto', 'lean_sac', 'sac' or 'crossq', got {kind!r}.")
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
    numbers at the same speed here; docs/experiments/epoch-cost.md), so it is off by default and committed runs
    re-run to identical rows. A resumed run keeps the setting saved in its checkpoint."""
    fused = cfg.optim.get("fused", False)
    if not isinstance(fused, bool):
        raise ValueError(f"optim.fused must be true or false, got {fused!r}.")
    betas = (0.9, 0.999)  # torch's default
    if isinstance(loss, CrossQLoss):  # CrossQ's Adam for actor and critic: a shorter first-moment memory (beta1 0.5)
        betas = (float(cfg.optim.crossq.adam_beta1), 0.999)
    if isinstance(loss, LeanSACLoss):
        params = [
            {"params": list(loss.actor_network.parameters())},
            {"params": list(loss.qvalue.parameters())},
            {"params": [loss.log_alpha]},
        ]
    else:
        # CrossQ's critic also holds running statistics: its trainable entries only. (SACLoss's lists stay whole,
        # fixed Fourier frequencies included, so that committed runs' optimizer states load.)
        trainable = (lambda p: p.requires_grad) if isinstance(loss, CrossQLoss) else (lambda p: True)
        params = [
            {"params": [p for p in loss.actor_network_params.flatten_keys().values() if trainable(p)]},
            {"params": [p for p in loss.qvalue_network_params.flatten_keys().values() if trainable(p)]},
            {"params": [loss.log_alpha], "betas": (0.9, 0.999)},  # the temperature keeps torch's (CrossQ's too)
        ]
    return torch.optim.Adam(params, lr=cfg.optim.lr, betas=betas, fused=fused)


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
