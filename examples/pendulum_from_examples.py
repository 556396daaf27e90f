"""MURAL on an env of one's own: gymnasium's Pendulum swung up from success examples, with TorchRL's SAC or PPO.

No reward function: the user gives states that count as success (the pendulum upright and slow), a meta-NML
success classifier (positives: those examples; negatives: visited states) is refit every epoch, and its
uncertainty-aware probability is the reward. The env's own reward is kept under ``("next", "env_reward")``
for reporting only.

    python examples/pendulum_from_examples.py                                # SAC, reward relabelled after fits
    python examples/pendulum_from_examples.py --placement replay_buffer      # scored on every sampled batch
    python examples/pendulum_from_examples.py --placement collector          # frozen when collected (the paper)
    python examples/pendulum_from_examples.py --placement env                # a transform on the env itself
    python examples/pendulum_from_examples.py --algo ppo --placement env     # PPO: env or collector placement
    python examples/pendulum_from_examples.py --parallel-envs 2              # a ParallelEnv (reward on the batch)

Each epoch prints the mean learned reward and the share of steps with the pendulum upright (cos θ > 0.95).
"""

from __future__ import annotations

import argparse
import math
from functools import partial

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymEnv, ParallelEnv, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, SACLoss, SoftUpdate
from torchrl.objectives.value import GAE

from torchrl_mural.nml import MetaNML
from torchrl_mural.training import ClassifierTrainer, RewardPipeline
from torchrl_mural.transforms import MetaNMLRewardTransform

PLACEMENTS = ("refresh", "replay_buffer", "collector", "env")


def upright_examples(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``n`` success examples in Pendulum's observation space ``(cos θ, sin θ, θ')``: |θ| < 0.15, |θ'| < 0.5."""
    theta = (torch.rand(n, generator=generator) * 2 - 1) * 0.15
    speed = (torch.rand(n, generator=generator) * 2 - 1) * 0.5
    return torch.stack([theta.cos(), theta.sin(), speed], dim=-1)


def upright_share(observation: torch.Tensor) -> float:
    """The share of states with the pendulum within ~18° of upright (ground truth, for the printout only)."""
    return float((observation[..., 0] > 0.95).float().mean())


def make_env(parallel_envs: int, reward: MetaNMLRewardTransform | None):
    """Pendulum (one env, or a ParallelEnv of several); ``reward``: the env placement of the learned reward.
    On a ParallelEnv the transform sits on the batched env, in this process, where it sees every fit (inside the
    workers it would score with a stale copy of the classifier, and it refuses to)."""
    base = GymEnv("Pendulum-v1") if parallel_envs <= 1 else ParallelEnv(parallel_envs, partial(GymEnv, "Pendulum-v1"))
    return base if reward is None else TransformedEnv(base, reward)


def make_actor(env, hidden: int, *, return_log_prob: bool) -> ProbabilisticActor:
    spec = env.action_spec_unbatched
    net = nn.Sequential(MLP(out_features=2 * spec.shape[-1], num_cells=[hidden, hidden]), NormalParamExtractor())
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=return_log_prob,
    )


def main(argv: list[str] | None = None) -> list[dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", choices=("sac", "ppo"), default="sac")
    parser.add_argument("--placement", choices=PLACEMENTS, default="refresh")
    parser.add_argument("--frames", type=int, default=100_000, help="total env steps")
    parser.add_argument("--frames-per-epoch", type=int, default=1000)
    parser.add_argument("--updates-per-epoch", type=int, default=None, help="SAC updates (default: one per step)")
    parser.add_argument("--hidden", type=int, default=256, help="actor / critic width")
    parser.add_argument("--classifier-hidden", type=int, nargs=2, default=(512, 512))
    parser.add_argument("--pool", type=int, nargs=2, default=(1024, 4096), help="positives, negatives per fit")
    parser.add_argument("--parallel-envs", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.algo == "ppo" and args.placement not in ("env", "collector"):
        parser.error("PPO learns from each fresh batch: use --placement env or collector.")
    torch.manual_seed(args.seed)

    # --- the reward: success examples -> meta-NML classifier -> reward transform (library defaults otherwise)
    success_examples = upright_examples(150)
    classifier = MetaNML(
        3, hidden_sizes=tuple(args.classifier_hidden), num_pool_positives=args.pool[0], num_pool_negatives=args.pool[1]
    )
    on_env = args.placement == "env"
    # r_t = p_NML(success | s_t): over ("next", "reward") on collected transitions; on the env, its own key
    reward_key = "learned_reward" if on_env else "reward"
    reward = MetaNMLRewardTransform(classifier, out_keys=[reward_key])
    env = make_env(args.parallel_envs, reward if on_env else None)
    env.set_seed(args.seed)

    # --- the visited states the classifier is refit on every epoch (the SAC buffer itself, or a state buffer)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=256)
    trainer = ClassifierTrainer(classifier, success_examples, buffer, negatives_per_fit=args.pool[1])
    transforms = [] if on_env else [reward]
    placement = "collector" if on_env or args.algo == "ppo" else args.placement
    pipeline = RewardPipeline(
        transforms, {"classifier": trainer}, placement=placement, replay_buffer=buffer, model=classifier
    )

    actor = make_actor(env, args.hidden, return_log_prob=args.algo == "ppo")
    if args.algo == "sac":
        qvalue = ValueOperator(MLP(out_features=1, num_cells=[args.hidden, args.hidden]), ["observation", "action"])
        with torch.no_grad():
            actor(env.fake_tensordict())
            qvalue(env.fake_tensordict())
        loss = SACLoss(actor, qvalue, num_qvalue_nets=2, delay_qvalue=True)
        loss.set_keys(reward=reward_key)
        loss.make_value_estimator(gamma=0.99)
        target_update = SoftUpdate(loss, tau=0.005)
    else:
        critic = ValueOperator(MLP(out_features=1, num_cells=[args.hidden, args.hidden]), ["observation"])
        with torch.no_grad():
            actor(env.fake_tensordict())
            critic(env.fake_tensordict())
        loss = ClipPPOLoss(actor, critic, entropy_coeff=1e-3)
        advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
        advantage.set_keys(reward=reward_key)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4)

    collector = Collector(
        env, actor, frames_per_batch=args.frames_per_epoch, total_frames=args.frames, postproc=pipeline.postproc
    )
    history = []
    for epoch, batch in enumerate(collector):
        batch = batch.reshape(-1)
        buffer.extend(batch)
        if args.algo == "sac":
            for _ in range(args.updates_per_epoch or args.frames_per_epoch):
                sample = buffer.sample()
                losses = loss(sample)
                optimizer.zero_grad()
                (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]).backward()
                optimizer.step()
                target_update.step()
        else:
            for _ in range(4):  # PPO: a few passes of minibatches over the fresh batch and its learned rewards
                with torch.no_grad():
                    advantage(batch)
                for minibatch in batch[torch.randperm(len(batch))].split(64):
                    losses = loss(minibatch)
                    optimizer.zero_grad()
                    (losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]).backward()
                    nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                    optimizer.step()
        collector.update_policy_weights_()
        # the classifier's schedule: refit on the success examples vs the stored states, then relabel if needed
        metrics = pipeline.step(epoch) if len(buffer) >= pipeline.min_states else {}
        pipeline.after_update()
        row = {
            "epoch": epoch,
            # the classifier's reward of the batch's states (on the batch itself unless labelled at sampling time)
            "learned_reward": float(reward.reward(batch["observation"]).mean()),
            "env_reward": float(batch["next", "reward" if on_env else "env_reward"].mean()),
            "upright": upright_share(batch["next", "observation"]),
            **{k: v for k, v in metrics.items() if math.isfinite(v)},
        }
        history.append(row)
        print(", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
    collector.shutdown()
    if not env.is_closed:
        env.close()
    return history


if __name__ == "__main__":
    main()
