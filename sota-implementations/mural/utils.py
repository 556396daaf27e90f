"""Builders for the MURAL training script (TorchRL sota style): envs, classifier, reward, SAC agent, buffer, logger.

Everything that a second script (PPO, another env) could reuse lives in the package; this file only wires configs.
"""
from __future__ import annotations

import inspect
import json
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.record.loggers import get_logger

from torchrl_mural.data import GridDiscretizer
from torchrl_mural.envs import PointMazeEnv
from torchrl_mural.nml import MetaNML, MLEClassifier, NaiveCNML, SuccessClassifier, TabularCNML
from torchrl_mural.transforms import ClassifierRewardTransform, MetaNMLRewardTransform

# Schedule keys of the classifier group, read by the trainer rather than the classifier's constructor.
SCHEDULE_KEYS = ("name", "every_epochs", "fit_steps", "initial_fit_steps", "negatives_per_fit")


# ----------------------------------------------------------------------------------------------------------- envs
def make_env(cfg: DictConfig, *, batch_size: int, seed: int) -> EnvBase:
    """The env of ``cfg.env`` with ``batch_size`` copies stepping as one batch."""
    env_cfg = cfg.env
    if env_cfg.kind == "point_maze":
        return PointMazeEnv(
            env_cfg.layout,
            batch_size=[batch_size],
            device=cfg.device,
            shuffled_grid=env_cfg.shuffled_grid,
            shuffle_seed=env_cfg.shuffle_seed,
            hidden_rewards=env_cfg.hidden_rewards,
            max_episode_steps=env_cfg.max_episode_steps,
            seed=seed,
        )
    raise ValueError(f"Unknown env.kind {env_cfg.kind!r}; available: ['point_maze'].")


# ---------------------------------------------------------------------------------------------------- classifier
def _accepted(cls, options: dict) -> dict:
    params = inspect.signature(cls.__init__).parameters
    return {k: v for k, v in options.items() if k in params}


def make_classifier(cfg: DictConfig, env: EnvBase) -> SuccessClassifier:
    """The success classifier of ``cfg.classifier`` for the env's classifier input."""
    options = OmegaConf.to_container(cfg.classifier, resolve=True)
    name = options["name"]
    in_features = sum(env.observation_spec[k].shape[-1] for k in cfg.env.classifier_keys)
    if "hidden_sizes" in options:
        options["hidden_sizes"] = tuple(options["hidden_sizes"])
    if name == "meta_nml":
        return MetaNML(in_features, **_accepted(MetaNML, options))
    if name == "mle":
        return MLEClassifier(in_features, **_accepted(MLEClassifier, options))
    if name == "tabular":
        box = env.observation_spec[cfg.env.classifier_keys[0]]
        low = box.space.low.reshape(-1, in_features)[0]
        high = box.space.high.reshape(-1, in_features)[0]
        return TabularCNML(discretizer=GridDiscretizer(low, high, int(options["bins"])))
    if name == "naive_cnml":
        layers, width = [], in_features
        for h in options["hidden_sizes"]:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        model = nn.Sequential(*layers, nn.Linear(width, 2))
        return NaiveCNML(model, in_features, **_accepted(NaiveCNML, {k: v for k, v in options.items() if k != "hidden_sizes"}))
    raise ValueError(f"Unknown classifier.name {name!r}; available: ['meta_nml', 'mle', 'tabular', 'naive_cnml'].")


def make_reward_transform(cfg: DictConfig, classifier: SuccessClassifier) -> ClassifierRewardTransform:
    """The learned-reward transform of ``cfg.baseline``; it writes ``("next", "reward")``."""
    kwargs = dict(
        in_keys=list(cfg.env.classifier_keys),
        out_keys=["reward"],
        reward_type=cfg.baseline.reward_type,
        score=cfg.baseline.score,
        scale=cfg.baseline.reward_scale,
    )
    if isinstance(classifier, MetaNML):
        return MetaNMLRewardTransform(classifier, **kwargs)
    return ClassifierRewardTransform(classifier, **kwargs)


# --------------------------------------------------------------------------------------------------------- agent
def make_sac_agent(cfg: DictConfig, env: EnvBase) -> tuple[ProbabilisticActor, ValueOperator]:
    """Tanh-Gaussian actor and Q network (``cfg.network.hidden_sizes``, ReLU), initialised on a fake batch."""
    action_spec = env.action_spec_unbatched
    hidden = list(cfg.network.hidden_sizes)
    actor_net = nn.Sequential(
        MLP(num_cells=hidden, out_features=2 * action_spec.shape[-1], activation_class=nn.ReLU),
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
    qvalue = ValueOperator(MLP(num_cells=hidden, out_features=1, activation_class=nn.ReLU), in_keys=["observation", "action"])
    fake = env.fake_tensordict()
    with torch.no_grad():
        actor(fake)
        qvalue(fake)
    return actor, qvalue


def make_loss(cfg: DictConfig, actor, qvalue) -> tuple[SACLoss, SoftUpdate]:
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        delay_actor=False,
        delay_qvalue=True,
        alpha_init=cfg.optim.alpha_init,
    )
    loss.make_value_estimator(gamma=cfg.optim.gamma)
    return loss, SoftUpdate(loss, tau=cfg.optim.tau)


def make_optimizer(cfg: DictConfig, loss: SACLoss) -> torch.optim.Optimizer:
    """One Adam over actor, critics and the entropy temperature (all at ``cfg.optim.lr``)."""
    params = [
        {"params": list(loss.actor_network_params.flatten_keys().values())},
        {"params": list(loss.qvalue_network_params.flatten_keys().values())},
        {"params": [loss.log_alpha]},
    ]
    return torch.optim.Adam(params, lr=cfg.optim.lr)


def make_replay_buffer(cfg: DictConfig, transform=None) -> TensorDictReplayBuffer:
    """Uniform buffer over a lazy tensor storage; sampling runs in the main thread (no prefetch) so that a
    relabelling transform always uses the current classifier."""
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.replay_buffer.size), batch_size=cfg.optim.batch_size)
    if transform is not None:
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
    return get_logger(backend, logger_name=str(run_dir / "logs"), experiment_name=f"{cfg.baseline.name}_{cfg.env.name}", **kwargs)


class MetricsFile:
    """One JSON line of metrics per epoch in ``<run_dir>/metrics.jsonl`` (appended, so a resumed run continues it)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, row: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")

    def rows(self) -> list[dict]:
        if not self.path.exists():
            return []
        return [json.loads(line) for line in self.path.read_text().splitlines() if line.strip()]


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
