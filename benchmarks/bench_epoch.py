"""The cost of one training epoch per phase against the replay size (MURAL, VICE), and the SAC step against a
plain-torch SAC step, side by side in one run on one thread.

For each method and replay size the script builds the training script's own objects (:mod:`torchrl_mural.builders`:
the task, the reward pipeline, the SAC agent, the cpu preset), fills the buffer with synthetic maze transitions
(uniform free positions, small moves), runs one warm-up epoch and then times one epoch phase by phase: collect (1000
env steps), label (at collection / refresh / grid rebuild), SAC update (1000 updates; with
``reward_placement=replay_buffer`` this includes relabelling each sampled batch), classifier fit, eval, checkpoint
(amortised over ``checkpoint.every_epochs``). Schemes (``--schemes``): ``refresh`` (MURAL's default: the whole
buffer relabelled after each classifier update), ``replay_buffer`` (every sample relabelled), ``grid``
(``baseline.reward_cache=64``: the reward read from a grid rebuilt after each update, every sample relabelled from
it). The grid's interpolation error against the exact classifier on stored states is reported as ``grid_error``
(mean absolute difference).

The SAC step is timed for the script's ``SACUpdater`` (``SACLoss`` + one Adam + ``SoftUpdate``, cpu-preset networks,
batch 256) next to a reference SAC step written here in plain torch with the same networks, the step as it was
before the lean changes (five Python floats read per update), and variants (fused Adam, ``optim.fused=true``;
``SACLoss(deactivate_vmap=True)``, ``LeanSACLoss``: the same losses with the Q ensemble as stacked weights).
``--sac-only`` times the SAC step alone (``benchmarks/results/bench_epoch_sac.{md,json}``).

    python benchmarks/bench_epoch.py            # sizes 10k, 100k, 500k, 1M (~20 min on 2 vCPUs)
    python benchmarks/bench_epoch.py --quick    # sizes 2k, 20k, 100 updates per epoch (a test, not a result)

Results: ``benchmarks/results/bench_epoch[_quick].{md,json}`` with the hardware named; the last line printed is
one JSON object with ``mural_epoch_s`` and ``vice_epoch_s`` (keyed by replay size), ``sac_step_ms`` and
``plain_sac_step_ms``. Other processes on a shared machine inflate every number: compare ratios from one run.
"""

from __future__ import annotations

import torch

torch.set_flush_denormal(True)  # before the first op, as the training script

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from torchrl_mural.benchmarking import cpu_model  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
from torchrl_mural import builders  # noqa: E402

from hydra import compose, initialize_config_dir  # noqa: E402
from torch import nn  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402

from torchrl_mural.training import SAC_METRICS, SACUpdater, evaluate_policy, save_checkpoint  # noqa: E402
from torchrl_mural.objectives import LeanSACLoss, LeanSoftUpdate  # noqa: E402
from torchrl_mural.transforms import GridRewardCache  # noqa: E402

SCRIPT_STEP = "SACUpdater, SACLoss (metrics read once per call)"
LEAN_STEP = "SACUpdater, LeanSACLoss (stacked Q ensemble: the default, SACLoss's numbers to the bit)"
CROSSQ_STEP = "SACUpdater, CrossQLoss, actor every update (optim.loss=crossq optim.crossq.policy_delay=1)"
CROSSQ_DELAYED_STEP = "SACUpdater, CrossQLoss, actor every 3rd update (optim.loss=crossq; per update)"
# Each scheme names its reward cache and adaptation draw: the cpu preset's "auto" would put every MURAL scheme on
# the grid with the kernel draw, and the schemes compare placements at one labelling cost.
_SHARED = ["classifier.adaptation_mode=shared"]
SCHEMES = {
    "refresh": ["baseline.reward_placement=refresh", "baseline.reward_cache=null", *_SHARED],
    "replay_buffer": ["baseline.reward_placement=replay_buffer", "baseline.reward_cache=null", *_SHARED],
    "grid": ["baseline.reward_placement=replay_buffer", "baseline.reward_cache=64", *_SHARED],
}


def config(method: str, size: int, extra: list[str]):
    overrides = [
        "preset=cpu",
        # the learner and draw of the committed tables (SACLoss, 1 update per env step, meta-NML's fresh draw per
        # call: the "exact's own noise" column); sac_step_rows times LeanSACLoss next to SACLoss
        "optim.loss=sac",
        "optim.utd_ratio=1.0",
        *(["classifier.query_draw=resample"] if method == "mural" else []),
        f"baseline={method}",
        f"replay_buffer.size={size + 5000}",
        "classifier.initial_fit_steps=16",
        *extra,
    ]  # steady state: the fit of every later epoch
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return builders.resolve_config(compose("config", overrides=overrides))


def fill(replay_buffer, template, env, n: int, generator: torch.Generator) -> None:
    """``n`` synthetic transitions shaped like ``template`` (a collected batch): uniform free positions, moves of
    up to 0.5, so the buffer covers the maze as a long run's does."""
    layout = env.layout
    done = 0
    while done < n:
        k = min(50_000, n - done)
        td = template[torch.randint(len(template), (k,), generator=generator)].clone()
        pos = (torch.rand(4 * k, 2, generator=generator) * 2 - 1) * layout.boundary
        pos = pos[~env.is_in_wall(pos)][:k]
        nxt = (pos + 0.5 * (torch.rand(len(pos), 2, generator=generator) * 2 - 1)).clamp(
            -layout.boundary, layout.boundary
        )
        td = td[: len(pos)]
        td["position"], td["observation"] = pos, env.observe(pos)
        td["next", "position"], td["next", "observation"] = nxt, env.observe(nxt)
        replay_buffer.extend(td)
        done += len(td)


class Run:
    """The training script's objects for one method, scheme and replay size, with a filled buffer."""

    def __init__(self, method: str, scheme: str, size: int, quick: bool) -> None:
        torch.manual_seed(0)
        self.cfg = cfg = config(method, size, SCHEMES[scheme] if method == "mural" else [])
        self.task = task = builders.make_task(cfg)
        self.env = builders.make_env(cfg, batch_size=cfg.collector.num_envs, seed=0, task=task)
        self.eval_env = builders.make_env(cfg, batch_size=cfg.eval.num_episodes, seed=1, task=task)
        examples = task.goal_examples(cfg.env.num_goal_examples, generator=torch.Generator().manual_seed(0))
        self.rb = builders.make_replay_buffer(cfg)
        self.pipeline = builders.make_reward_pipeline(cfg, self.env, task, self.rb, examples)
        self.actor, qvalue = builders.make_sac_agent(cfg, self.env)
        loss, target = builders.make_loss(cfg, self.actor, qvalue)
        self.updater = SACUpdater(loss, builders.make_optimizer(cfg, loss), target)
        self.collector = iter(
            Collector(
                self.env,
                self.actor,
                frames_per_batch=cfg.collector.frames_per_batch,
                total_frames=-1,
                postproc=self.pipeline.postproc,
                auto_register_policy_transforms=False,
            )
        )
        self.num_updates = 100 if quick else int(cfg.collector.frames_per_batch * cfg.optim.utd_ratio)
        template = next(self.collector).reshape(-1)
        fill(self.rb, template, self.env, size - len(template), torch.Generator().manual_seed(1))
        self.rb.extend(template)
        self.epoch = 0

    def epoch_phases(self) -> dict[str, float]:
        """One epoch of the training loop, phase by phase (seconds)."""
        pipeline, t = self.pipeline, {}
        pipeline.pop_timings()
        start = time.perf_counter()
        batch = next(self.collector)
        t["collect"] = time.perf_counter() - start - pipeline.timings["label"]
        self.rb.extend(batch.reshape(-1))
        start = time.perf_counter()
        self.updater.update(self.rb, self.num_updates, on_batch=pipeline.on_sac_batch)
        t["sac_update"] = time.perf_counter() - start
        pipeline.step(self.epoch)
        pipeline.after_update()
        self.epoch += 1
        timings = pipeline.pop_timings()
        t["classifier_fit"] = timings.get("classifier_train", 0.0)
        t["label"] = timings.get("label", 0.0)
        start = time.perf_counter()
        evaluate_policy(self.actor, self.eval_env, max_steps=self.cfg.env.max_episode_steps)
        t["eval"] = (time.perf_counter() - start) / self.cfg.eval.every_epochs  # amortised
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            save_checkpoint(folder, {"loss": self.updater.state_dict(), **pipeline.state_dict()}, self.rb, step=1)
            t["checkpoint"] = (time.perf_counter() - start) / self.cfg.checkpoint.every_epochs  # amortised
        t["epoch"] = sum(t.values())
        return t

    def grid_error(self, points: int = 4096) -> tuple[float | None, float | None]:
        """Mean |grid-cached reward - exact reward| on stored states, and the same between two exact calls (the
        exact reward's own call-to-call noise: a shared adaptation minibatch is drawn per call); None without a
        cache."""
        cache = next((t for t in self.pipeline.transforms if isinstance(t, GridRewardCache)), None)
        if cache is None:
            return None, None
        x = self.rb.storage[torch.randint(len(self.rb), (points,))]["observation"]
        exact = cache.transform.reward(x)
        return float((cache.reward(x) - exact).abs().mean()), float((cache.transform.reward(x) - exact).abs().mean())


def epoch_rows(sizes: list[int], schemes: list[str], quick: bool) -> list[dict]:
    rows = []
    for method in ("mural", "vice"):
        for scheme in schemes if method == "mural" else ["replay_buffer"]:
            for size in sizes:
                run = Run(method, scheme, size, quick)
                run.epoch_phases()  # warm-up: the first fit, lazy buffers, allocator
                phases = run.epoch_phases()
                error, noise = run.grid_error()
                row = {
                    "method": method,
                    "scheme": scheme,
                    "replay_size": size,
                    "updates": run.num_updates,
                    **{k: round(v, 3) for k, v in phases.items()},
                    "grid_error": error,
                    "exact_noise": noise,
                }
                print(row, flush=True)
                rows.append(row)
    return rows


# ------------------------------------------------------------------------------------------------ the SAC step
class PlainSAC:
    """SAC written in plain torch with given actor / Q networks: the reference step (same math as ``SACLoss`` with
    two Q nets, l2 loss, target Q nets only, automatic entropy temperature)."""

    def __init__(
        self,
        actor_net: nn.Module,
        q_nets: list[nn.Module],
        *,
        lr: float,
        gamma: float,
        tau: float,
        target_entropy: float,
    ) -> None:
        self.actor, self.qs = actor_net, nn.ModuleList(q_nets)
        self.targets = copy.deepcopy(self.qs).requires_grad_(False)
        self.log_alpha = torch.zeros((), requires_grad=True)
        params = [*self.actor.parameters(), *self.qs.parameters(), self.log_alpha]
        self.optimizer = torch.optim.Adam(params, lr=lr)
        self.gamma, self.tau, self.target_entropy = gamma, tau, target_entropy

    def _sample(self, obs):
        loc, raw = self.actor(obs).chunk(2, -1)
        scale = nn.functional.softplus(raw + 0.5413) + 1e-4  # biased softplus, as NormalParamExtractor
        normal = torch.distributions.Normal(loc, scale)
        u = normal.rsample()
        action = torch.tanh(u)
        log_prob = (normal.log_prob(u) - torch.log1p(-action.pow(2) + 1e-6)).sum(-1)
        return action, log_prob

    def step(self, obs, action, reward, next_obs, done) -> None:
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_logp = self._sample(next_obs)
            target_q = torch.stack([q(torch.cat([next_obs, next_action], -1)) for q in self.targets]).min(0).values
            y = reward + self.gamma * (1 - done) * (target_q.squeeze(-1) - alpha * next_logp).unsqueeze(-1)
        q_loss = sum(((q(torch.cat([obs, action], -1)) - y) ** 2).mean() for q in self.qs)
        new_action, logp = self._sample(obs)
        q_pi = torch.stack([q(torch.cat([obs, new_action], -1)) for q in self.qs]).min(0).values.squeeze(-1)
        actor_loss = (alpha * logp - q_pi).mean()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.optimizer.zero_grad(set_to_none=True)
        (q_loss + actor_loss + alpha_loss).backward()
        self.optimizer.step()
        with torch.no_grad():
            for p, tp in zip(self.qs.parameters(), self.targets.parameters()):
                tp.lerp_(p, self.tau)


def _mlp(width: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    layers = []
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    return nn.Sequential(*layers, nn.Linear(width, out))


def _encoded(encoder, hidden, out):
    return nn.Sequential(encoder, _mlp(encoder.out_features, hidden, out))


class _QWithAction(nn.Module):
    """Q(s, a) on cat(s, a) with the state encoded: the script's EncodedMLP in plain torch."""

    def __init__(self, encoder, hidden):
        super().__init__()
        self.encoder = encoder
        self.net = _mlp(encoder.out_features + 2, hidden, 1)

    def forward(self, sa):
        return self.net(torch.cat([self.encoder(sa[..., :2]), sa[..., 2:]], -1))


def sac_step_rows(steps: int) -> list[dict]:
    from torchrl_mural.modules import FourierFeatures

    cfg = config("mural", 10_000, [])  # TorchRL's SACLoss; the lean loss is built below
    task = builders.make_task(cfg)
    env = builders.make_env(cfg, batch_size=cfg.collector.num_envs, seed=0, task=task)
    rb = builders.make_replay_buffer(cfg)
    template = env.rollout(100, break_when_any_done=False).reshape(-1)
    fill(rb, template, env, 10_000, torch.Generator().manual_seed(1))
    hidden = tuple(cfg.network.hidden_sizes)
    fused_cfg = config("mural", 10_000, ["optim.fused=true"])

    def script_updater(fused: bool = False, **loss_kwargs):
        torch.manual_seed(0)
        actor, qvalue = builders.make_sac_agent(cfg, env)
        loss, target = builders.make_loss(cfg, actor, qvalue, **loss_kwargs)
        optimizer = builders.make_optimizer(fused_cfg if fused else cfg, loss)
        return SACUpdater(loss, optimizer, target)

    def earlier_step(updater: SACUpdater):
        """The body of the update loop before issue 14's lean change (five Python floats read per update),
        without ``update()``'s per-call overhead."""

        def step():
            loss_td = updater.loss_module(rb.sample())
            loss = loss_td["loss_actor"] + loss_td["loss_qvalue"] + loss_td["loss_alpha"]
            bool(torch.isfinite(loss))
            updater.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            updater.optimizer.step()
            updater.target_updater.step()
            [float(loss_td[key].detach()) for key in SAC_METRICS]

        return step

    def lean_updater():
        torch.manual_seed(0)
        actor, qvalue = builders.make_sac_agent(cfg, env)
        lean = LeanSACLoss(actor, qvalue, gamma=cfg.optim.gamma, alpha_init=cfg.optim.alpha_init)
        optimizer = torch.optim.Adam(lean.parameters(), lr=cfg.optim.lr)
        return SACUpdater(lean, optimizer, LeanSoftUpdate(lean, tau=cfg.optim.tau))

    def crossq_updater(delay: int):
        crossq_cfg = config("mural", 10_000, ["optim.loss=crossq", f"optim.crossq.policy_delay={delay}"])
        torch.manual_seed(0)
        actor, qvalue = builders.make_sac_agent(crossq_cfg, env)
        loss, target = builders.make_loss(crossq_cfg, actor, qvalue)
        optimizer = builders.make_optimizer(crossq_cfg, loss)
        return SACUpdater(loss, optimizer, target, policy_delay=builders.policy_delay(crossq_cfg))

    variants = {
        SCRIPT_STEP: script_updater(),
        LEAN_STEP: lean_updater(),
        "SACUpdater, fused Adam (optim.fused=true)": script_updater(fused=True),
        "SACUpdater, SACLoss(deactivate_vmap=True)": script_updater(deactivate_vmap=True),
    }
    fourier = dict(cfg.network.fourier)
    plain = PlainSAC(
        _encoded(FourierFeatures(2, fourier["num_features"], sigma=fourier["sigma"], seed=0), hidden, 4),
        [
            _QWithAction(FourierFeatures(2, fourier["num_features"], sigma=fourier["sigma"], seed=0), hidden)
            for _ in range(2)
        ],
        lr=cfg.optim.lr,
        gamma=cfg.optim.gamma,
        tau=cfg.optim.tau,
        target_entropy=-2.0,
    )

    def plain_step():
        s = rb.sample()
        plain.step(
            s["observation"],
            s["action"],
            s["next", "reward"],
            s["next", "observation"],
            s["next", "terminated"].float(),
        )

    timers = {name: (lambda u=u: u.update(rb, 1)) for name, u in variants.items()}
    timers["earlier step (five floats read per update)"] = earlier_step(script_updater())
    timers[CROSSQ_STEP] = lambda u=crossq_updater(1): u.update(rb, 1)
    # a period of CrossQ's schedule (2 critic-only updates, 1 full) per call, reported per update
    updates_per_call = {CROSSQ_DELAYED_STEP: 3}
    timers[CROSSQ_DELAYED_STEP] = lambda u=crossq_updater(3): u.update(rb, 3)
    timers["plain torch SAC (reference)"] = plain_step
    times = {name: [] for name in timers}
    for _ in range(5):  # warm-up
        for fn in timers.values():
            fn()
    for _ in range(steps):  # interleaved, so that load changes hit every variant alike
        for name, fn in timers.items():
            start = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - start) / updates_per_call.get(name, 1))
    ref = statistics.median(times["plain torch SAC (reference)"])
    return [
        {
            "variant": name,
            "ms_per_step": round(statistics.median(v) * 1e3, 3),
            "ratio_to_plain": round(statistics.median(v) / ref, 3),
        }
        for name, v in times.items()
    ]


def to_markdown(meta: dict, epochs: list[dict], sac: list[dict]) -> str:
    lines = [
        f"# Epoch cost against the replay size{' (--quick)' if meta['quick'] else ''}",
        "",
        f"Hardware: {meta['cpu']}, {meta['cores']} cores, torch {meta['torch']}, {meta['threads']} thread(s). "
        f"Date: {meta['date']}. Load average (1, 5, 15 min) at start {meta['loadavg_start']}, at end "
        f"{meta['loadavg_end']} (other processes share the cores: compare within this table).",
        "",
        "## One epoch, phase by phase (seconds; eval and checkpoint amortised over their period)",
        "",
        "| method | scheme | replay size | updates | collect | label | SAC update | classifier fit | eval | "
        "checkpoint | epoch | grid error (exact's own noise) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in epochs:
        grid = "" if r["grid_error"] is None else f"{r['grid_error']:.4f} ({r['exact_noise']:.4f})"
        lines.append(
            f"| {r['method']} | {r['scheme']} | {r['replay_size']:,} | {r['updates']} | {r['collect']:.2f} | "
            f"{r['label']:.2f} | {r['sac_update']:.2f} | {r['classifier_fit']:.2f} | {r['eval']:.3f} | "
            f"{r['checkpoint']:.3f} | {r['epoch']:.2f} | {grid} |"
        )
    lines += [
        "",
        "## The SAC step (batch 256, cpu-preset networks; medians of interleaved steps)",
        "",
        "| variant | ms / step | ratio to plain torch |",
        "|---|---:|---:|",
    ]
    lines += [f"| {r['variant']} | {r['ms_per_step']:.2f} | {r['ratio_to_plain']:.2f} |" for r in sac]
    return "\n".join(lines) + "\n"


def summary(epochs: list[dict], sac: list[dict], scheme: str) -> dict:
    def per_size(method, sch):
        return {str(r["replay_size"]): r["epoch"] for r in epochs if r["method"] == method and r["scheme"] == sch}

    by_name = {r["variant"]: r["ms_per_step"] for r in sac}
    return {
        "mural_scheme": scheme,
        "mural_epoch_s": per_size("mural", scheme),
        "vice_epoch_s": per_size("vice", "replay_buffer"),
        "sac_step_ms": by_name[SCRIPT_STEP],
        "lean_sac_step_ms": by_name[LEAN_STEP],
        "crossq_step_ms": by_name[CROSSQ_DELAYED_STEP],
        "plain_sac_step_ms": by_name["plain torch SAC (reference)"],
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes 2k and 20k, 100 updates per epoch")
    parser.add_argument("--sizes", type=int, nargs="+", default=None)
    parser.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=list(SCHEMES))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sac-only", action="store_true", help="only the SAC step table (bench_epoch_sac.*)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    sizes = args.sizes or ([2_000, 20_000] if args.quick else [10_000, 100_000, 500_000, 1_000_000])
    meta = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "quick": args.quick,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "loadavg_start": list(os.getloadavg()),
    }
    epochs = [] if args.sac_only else epoch_rows(sizes, args.schemes, args.quick)
    sac = sac_step_rows(20 if args.quick else 300)
    meta["loadavg_end"] = list(os.getloadavg())
    md = to_markdown(meta, epochs, sac)
    print(md)
    result = summary(epochs, sac, args.schemes[-1])
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "bench_epoch_sac" if args.sac_only else ("bench_epoch_quick" if args.quick else "bench_epoch")
    (args.out / f"{stem}.md").write_text(md)
    (args.out / f"{stem}.json").write_text(
        json.dumps({"hardware": meta, "epochs": epochs, "sac": sac, "summary": result}, indent=1)
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
