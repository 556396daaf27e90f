"""The MURAL training script: Hydra composition of every choice, smoke runs, resume, multirun and aggregation."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_mural import training
from torchrl_mural.training import (
    MetricsFile,
    RewardPipeline,
    has_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    relabel_storage,
)
from torchrl_mural.transforms import KeepEnvRewardTransform

REPO = Path(__file__).resolve().parents[2]
SCRIPT_DIR = REPO / "sota-implementations" / "mural"
CONF = REPO / "conf"

ENVS = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
MAZES = [e for e in ENVS if yaml.safe_load((CONF / "env" / f"{e}.yaml").read_text())["kind"] == "point_maze"]
TASK_ENVS = [e for e in ENVS if e not in MAZES]
CLASSIFIERS = sorted(p.stem for p in (CONF / "classifier").glob("*.yaml"))
BASELINES = sorted(p.stem for p in (CONF / "baseline").glob("*.yaml"))
PRESETS = sorted(p.stem for p in (CONF / "preset").glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=overrides)


def test_public_names_of_the_contract():
    assert {"zigzag_maze", "spiral_maze", "double_sided_maze", "shuffled_zigzag_maze"} <= set(ENVS)
    assert {"meta_nml", "mle", "naive_cnml", "tabular"} <= set(CLASSIFIERS)
    assert {"mural", "vice", "vice_count", "vice_rnd", "ddl", "sac_sparse", "oracle"} <= set(BASELINES)
    assert {"smoke", "cpu", "paper"} <= set(PRESETS)


def test_optim_fused_reaches_adam_and_must_be_a_bool(builders):
    for fused in (False, True):
        cfg = builders.resolve_config(_compose(["preset=smoke", f"optim.fused={str(fused).lower()}"]))
        env = builders.make_env(cfg, batch_size=2, seed=0, task=builders.make_task(cfg))
        loss, _ = builders.make_loss(cfg, *builders.make_sac_agent(cfg, env))
        assert builders.make_optimizer(cfg, loss).defaults["fused"] is fused
    cfg = builders.resolve_config(_compose(["preset=smoke", "optim.fused=auto"]))
    with pytest.raises(ValueError, match="optim.fused must be true or false"):
        builders.make_optimizer(cfg, loss)


def test_env_goal_example_radius_reaches_the_task(builders):
    spread = builders.make_task(_compose(["env=zigzag_maze"]))  # ours: the examples over the success region
    authors = builders.make_task(_compose(["env=spiral_maze", "env.goal_example_radius=null"]))
    paper = builders.make_task(_compose(["env=shuffled_zigzag_maze", "preset=paper"]))
    assert spread.layout.goal_example_radius == 0.5
    assert authors.layout.goal_example_radius == paper.layout.goal_example_radius == 0.05
    assert builders.make_task(_compose(["env=double_sided_maze"])).layout.goal_example_low is not None  # a box
    with pytest.raises(ValueError, match="goal_example_radius"):
        builders.make_task(_compose(["env=double_sided_maze", "env.goal_example_radius=0.3"]))


@pytest.mark.parametrize(
    "overrides, bins, mode",
    [
        ([], 64, "kernel"),  # the cpu preset on a 2-D maze: grid-cached reward, kernel draw
        (["preset=paper"], None, "shared"),  # the paper: exact labels, the shared draw
        (["env=sawyer_push"], None, "shared"),  # no grid over a MuJoCo state: exact labels, the cheap draw
        (["baseline.reward_cache=null"], None, "shared"),
        (["baseline.reward_cache=32", "classifier.adaptation_mode=per_query"], 32, "per_query"),
    ],
)
def test_auto_reward_cache_and_adaptation_draw(builders, overrides, bins, mode):
    raw = _compose(overrides)
    assert (builders.reward_cache_bins(raw), builders.meta_nml_adaptation_mode(raw)) == (bins, mode)
    cfg = builders.resolve_config(raw)  # the run logs the values, not "auto"
    assert (cfg.baseline.reward_cache, cfg.classifier.adaptation_mode) == (bins, mode)


def test_reward_cache_rejects_a_bad_value(builders):
    for bad in ("64x64", "true", "0"):
        with pytest.raises(ValueError, match="baseline.reward_cache must be 'auto', null or a number of bins"):
            builders.reward_cache_bins(_compose([f"baseline.reward_cache={bad}"]))


@pytest.mark.parametrize("env", MAZES)
@pytest.mark.parametrize("classifier", CLASSIFIERS)
@pytest.mark.parametrize("baseline", BASELINES)
def test_every_combination_composes_and_builds(builders, env, classifier, baseline):
    cfg = _compose([f"env={env}", f"classifier={classifier}", f"baseline={baseline}", "preset=smoke"])
    assert cfg.env.name == env and cfg.classifier.name == classifier and cfg.baseline.name == baseline
    cfg = builders.resolve_config(cfg)  # the auto values made values
    task = builders.make_task(cfg)
    train_env = builders.make_env(cfg, batch_size=2, seed=0, task=task)
    clf = builders.make_reward_model(cfg, train_env)
    goal = task.goal_state()
    fits = {
        "classifier": classifier in builders.success_classifiers(),
        "distance": classifier == "dynamical_distance",
        "env": classifier == "none",
        "oracle": classifier == "none",
    }[cfg.baseline.reward]
    if not fits:  # e.g. baseline=ddl classifier=mle: a clear error naming both, before any training
        with pytest.raises(ValueError, match=f"baseline={baseline}.*classifier={classifier}"):
            builders.make_reward_transforms(cfg, clf, train_env, goal_state=goal)
        return
    transforms = builders.make_reward_transforms(cfg, clf, train_env, goal_state=goal)
    adds_env_reward = bool(cfg.env.get("add_env_reward")) and baseline != "sac_sparse"  # hidden rewards, last
    assert len(transforms) == {"sac_sparse": 0, "vice_count": 2, "vice_rnd": 2}.get(baseline, 1) + adds_env_reward
    if adds_env_reward:
        assert type(transforms[-1]).__name__ == "AddEnvRewardTransform"
    rb = builders.make_replay_buffer(cfg)
    learners = builders.make_reward_learners(cfg, clf, transforms, rb, task.goal_examples(8))
    pipeline = RewardPipeline(
        transforms, learners, placement=cfg.baseline.reward_placement, replay_buffer=rb, model=clf
    )
    if classifier != "naive_cnml":  # (naive CNML refuses queries before its first fit)
        rewards = task.reward_of_positions(pipeline.reward)(torch.zeros(3, 2))
        assert rewards.shape == (3,) and torch.isfinite(rewards).all()
    assert set(learners) <= {"classifier", "distance", "rnd"}


@pytest.fixture(scope="module")
def task_envs(builders):
    """``get(cfg)``: the task and a 2-env training env of ``cfg.env``, built once per env (the baseline does not enter
    them; building a MuJoCo task and its success examples is most of these tests' time)."""
    built = {}

    def get(cfg):
        if cfg.env.name not in built:
            task = builders.make_task(cfg)
            built[cfg.env.name] = task, builders.make_env(cfg, batch_size=2, seed=0, task=task)
        return built[cfg.env.name]

    return get


@pytest.mark.parametrize("env", TASK_ENVS)
@pytest.mark.parametrize("baseline", BASELINES)
def test_task_envs_compose_with_every_baseline(builders, task_envs, env, baseline):
    cfg = _compose([f"env={env}", f"baseline={baseline}", "preset=smoke"])
    task, train_env = task_envs(cfg)
    clf = builders.make_reward_model(cfg, train_env)
    if baseline == "vice_count":  # counts need a bounded state space: a clear error, not a wrong bonus
        with pytest.raises(ValueError, match="bounded spec"):
            builders.make_reward_transforms(cfg, clf, train_env, goal_state=task.goal_state())
        return
    transforms = builders.make_reward_transforms(cfg, clf, train_env, goal_state=task.goal_state())
    rb = builders.make_replay_buffer(cfg, transforms)
    rb.extend(train_env.rollout(5, break_when_any_done=False).reshape(-1))
    if transforms and baseline != "mural":  # (meta-NML needs a fit before a context-based query; plain works)
        assert torch.isfinite(rb.sample(4)["next", "reward"]).all()


@pytest.mark.parametrize("baseline", BASELINES)
def test_each_baseline_selects_its_reward_model(baseline):
    cfg = _compose([f"baseline={baseline}"])
    expected = {
        "mural": "meta_nml",
        "vice": "mle",
        "vice_count": "mle",
        "vice_rnd": "mle",
        "ddl": "dynamical_distance",
        "sac_sparse": "none",
        "oracle": "none",
    }[baseline]
    assert cfg.classifier.name == expected
    # ...and the command line still wins over the baseline's choice.
    assert _compose([f"baseline={baseline}", "classifier=tabular"]).classifier.name == "tabular"


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_presets_resolve(builders, preset):
    cfg = _compose([f"preset={preset}", "env=spiral_maze"])
    resolved = OmegaConf.to_container(cfg, resolve=True)
    if preset == "paper":
        assert resolved["classifier"]["hidden_sizes"] == [2048, 2048]
        assert resolved["classifier"]["outer_batch_size"] is None
        assert resolved["optim"]["batch_size"] == 1024 and resolved["collector"]["total_frames"] == 1_000_000
        vice = _compose(["preset=paper", "baseline=vice"]).classifier
        assert (vice.fit_steps, vice.mixup_alpha, vice.weight_decay, list(vice.hidden_sizes)) == (
            2,
            1.0,
            5e-3,
            [256, 256],
        )
        # The command line wins over the preset's per-classifier values (Hydra's precedence).
        given = ["preset=paper", "classifier.lambda_dist=1.0", "classifier.hidden_sizes=[64,64]"]
        clf = _compose(given).classifier
        assert clf.lambda_dist == 1.0 and list(clf.hidden_sizes) == [64, 64] and clf.outer_batch_size is None
    else:
        assert resolved["classifier"]["hidden_sizes"] == [512, 512]


def _run(args, cwd, timeout=600):
    env = dict(os.environ, MUJOCO_GL="disable", RL_WARNINGS="0")
    out = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-5000:]
    return out


def _metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _multirun(tmp_path: Path, group: str, choices: list[str]) -> Path:
    """One smoke run per choice of ``group``, as one Hydra multirun (one process: the imports are paid once); the
    runs land in ``<sweep>/<choice>/``."""
    sweep = tmp_path / "sweep"
    args = ["-m", f"{group}={','.join(choices)}", "preset=smoke", "logger=csv", "num_threads=1"]
    # From another working directory: the script finds its configs by itself.
    _run([*args, f"hydra.sweep.dir={sweep}", f"hydra.sweep.subdir=${{{group}.name}}"], cwd=tmp_path, timeout=1800)
    return sweep


@pytest.fixture(scope="module")
def env_smoke_runs(tmp_path_factory) -> Path:
    return _multirun(tmp_path_factory.mktemp("envs"), "env", ENVS)


@pytest.fixture(scope="module")
def baseline_smoke_runs(tmp_path_factory) -> Path:
    return _multirun(tmp_path_factory.mktemp("baselines"), "baseline", [b for b in BASELINES if b != "mural"])


@pytest.mark.slow  # end to end through the script
@pytest.mark.xdist_group("env_smoke_runs")  # one worker runs the module fixture's multirun
@pytest.mark.parametrize("env", ENVS)
def test_smoke_run_every_env(env, env_smoke_runs):
    run_dir = env_smoke_runs / env
    rows = _metrics(run_dir)
    assert [r["epoch"] for r in rows] == [1, 2, 3] and rows[-1]["frames"] == 600
    last = rows[-1]
    for key in (
        "eval/success_rate",
        "eval/final_distance",
        "train/learned_reward",
        "classifier/p_success_goal",
        "time/collect",
        "time/label",
        "time/classifier_train",
        "time/sac_update",
        "time/eval",
        "sac/loss_qvalue",
    ):
        assert key in last, key
    if env in MAZES:  # state-space pictures exist for the 2-D mazes only
        assert sorted(p.name for p in (run_dir / "pictures").iterdir()) == ["epoch_0002.png", "epoch_0003.png"]
    sides = [f"{phase}/{side}_share" for phase in ("train", "eval") for side in ("left", "right", "hidden")]
    if env == "double_sided_maze":  # the exploration claim's per-epoch record (issue 38)
        assert all(0.0 <= last[key] <= 1.0 for key in sides)
        assert 0 < last["train/left_share"] + last["train/right_share"] <= 1
    else:
        assert not any(key in last for key in sides)
    assert has_checkpoint(run_dir / "checkpoint")
    assert any((run_dir / "logs").rglob("*.csv"))


@pytest.mark.slow  # end to end through the script
@pytest.mark.xdist_group("baseline_smoke_runs")  # one worker runs the module fixture's multirun
@pytest.mark.parametrize("baseline", [b for b in BASELINES if b != "mural"])
def test_smoke_run_every_baseline(baseline, baseline_smoke_runs):
    run_dir = baseline_smoke_runs / baseline
    rows = _metrics(run_dir)
    assert rows[-1]["frames"] == 600 and all(math.isfinite(r["train/learned_reward"]) for r in rows[1:])
    own = {
        "vice": "classifier/p_success_goal",
        "vice_count": "classifier/p_success_goal",
        "vice_rnd": "rnd/loss",
        "ddl": "ddl/loss",
        "sac_sparse": "eval/success_rate",
        "oracle": "eval/success_rate",
    }[baseline]
    assert own in rows[-1]
    assert (run_dir / "pictures" / "epoch_0003.png").exists() and has_checkpoint(run_dir / "checkpoint")


@pytest.mark.slow  # end to end through the script
@pytest.mark.parametrize("env", ["zigzag_maze", "dmc_point_mass_easy"])
def test_oracle_with_fourier_features_runs_a_smoke_epoch_on_a_maze_and_a_task(env, tmp_path):
    run_dir = tmp_path / "run"
    _run(
        [
            f"env={env}",
            "baseline=oracle",
            "network.encoding=fourier",
            "network.critic_layer_norm=true",
            "preset=smoke",
            "collector.total_frames=400",
            "logger=csv",
            "num_threads=1",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
    )
    rows = _metrics(run_dir)
    assert rows[-1]["frames"] == 400 and math.isfinite(rows[-1]["sac/loss_qvalue"])
    # the oracle pays -0.25 x the ground-truth distance: negative, and never below -0.25 x the largest distance
    assert all(r["train/learned_reward"] < 0 for r in rows)
    # every epoch runs on num_threads, the last too (a SerialEnv's close at total_frames resets torch's count)
    assert [r["sys/torch_threads"] for r in rows] == [1] * len(rows)


def test_fourier_encoding_builds_into_actor_and_critic(builders):
    from torchrl_mural.modules import EncodedMLP, FourierFeatures

    cfg = _compose(["network.encoding=fourier", "network.fourier.num_features=8", "preset=smoke"])
    env = builders.make_env(cfg, batch_size=2, seed=0)
    actor, qvalue = builders.make_sac_agent(cfg, env)
    encoders = [m for m in actor.modules() if isinstance(m, FourierFeatures)]
    assert len(encoders) == 1 and encoders[0].out_features == 2 + 16
    assert isinstance(qvalue.module, EncodedMLP) and torch.equal(
        qvalue.module.encoder.frequencies, encoders[0].frequencies
    )
    with pytest.raises(ValueError, match="network.encoding must be 'none' or 'fourier', got 'rff'"):
        builders.make_sac_agent(_compose(["network.encoding=rff"]), env)


def test_a_tasks_learner_block_sets_the_fourier_scale_and_the_oracle_reward_scale(builders):
    from torchrl_mural.modules import FourierFeatures

    def built(overrides):
        cfg = builders.resolve_config(_compose(["baseline=oracle", *overrides]))
        env = builders.make_env(cfg, batch_size=2, seed=0)
        (encoder,) = [m for m in builders.make_sac_agent(cfg, env)[0].modules() if isinstance(m, FourierFeatures)]
        (oracle,) = builders.make_reward_transforms(cfg, None, env)
        return cfg, encoder, oracle

    cfg, encoder, oracle = built([])  # the mazes: no learner block
    assert (cfg.network.fourier.sigma, cfg.baseline.reward_scale, oracle.scale) == (1.0, 0.25, 0.25)
    block = ["+env.learner.fourier_sigma=8.0", "+env.learner.oracle_reward_scale=25.0"]
    cfg, scaled, oracle = built(block)
    assert (cfg.network.fourier.sigma, cfg.baseline.reward_scale, oracle.scale) == (8.0, 25.0, 25.0)
    torch.testing.assert_close(scaled.frequencies, 8.0 * encoder.frequencies)  # same seed, 8x the scale
    cfg, _, oracle = built([*block, "network.fourier.sigma=2.0", "baseline.reward_scale=1.0"])  # the command line wins
    assert (cfg.network.fourier.sigma, oracle.scale) == (2.0, 1.0)
    with pytest.raises(ValueError, match=r"env.learner has unknown keys \['sigma'\]"):
        builders.resolve_config(_compose(["+env.learner.sigma=8.0"]))


def test_the_door_runs_with_the_learner_its_oracle_gate_chose(builders):
    def resolved(overrides):
        cfg = builders.resolve_config(_compose(overrides))
        return cfg.network.fourier.sigma, cfg.baseline.reward_scale, cfg.collector.init_random_frames

    # docs/tasks.md: the door's gate passed with sigma 8, the oracle reward x100 and 20k random initial steps
    assert resolved(["env=sawyer_door", "baseline=oracle"]) == (8.0, 25, 20_000)
    assert resolved(["env=sawyer_door"])[::2] == (8.0, 20_000)  # every method runs on the same learner
    assert resolved(["env=zigzag_maze", "baseline=oracle"]) == (1.0, 0.25, 1000)  # the mazes keep the authors' 1000
    assert resolved(["env=sawyer_door", "collector.init_random_frames=500"])[2] == 500  # the command line wins
    assert resolved(["env=sawyer_door", "preset=smoke"])[2] == 200  # the smoke preset stays a few hundred frames


def test_meta_nml_defaults_and_the_papers_values(builders):
    from torchrl_mural.modules import FourierFeatures

    env = builders.make_env(_compose([]), batch_size=1, seed=0)
    ours = builders.make_classifier(_compose([]), env)  # the cpu preset keeps the classifier group's values
    assert isinstance(ours.input_encoder, FourierFeatures) and ours.input_encoder.out_features == 2 + 64
    assert (ours.queries_from, ours.inner_lr, ours.num_pool_negatives) == ("both", 0.1, 4096)
    assert ours.adaptation_mode == "kernel"  # "auto" with the maze's grid-cached reward
    paper_cfg = _compose(["preset=paper"])
    paper = builders.make_classifier(paper_cfg, env)
    assert paper.input_encoder is None and paper.network[0].in_features == 2
    assert (paper.queries_from, paper.inner_lr, paper.num_pool_negatives, paper.hidden_sizes) == (
        "negatives",
        0.01,
        1024,
        (2048, 2048),
    )
    assert paper.adaptation_mode == "shared"
    assert paper_cfg.classifier.negatives_per_fit == 1024
    with pytest.raises(ValueError, match="classifier.encoding must be 'none' or 'fourier', got 'rff'"):
        builders.make_classifier(_compose(["classifier.encoding=rff"]), env)


def test_refresh_placement_relabels_the_storage_with_the_current_models(builders):
    cfg = builders.resolve_config(_compose(["baseline=vice_count", "preset=smoke"]))
    env = builders.make_env(cfg, batch_size=2, seed=0)
    clf = builders.make_classifier(cfg, env)
    transforms = builders.make_reward_transforms(cfg, clf, env)
    rb = builders.make_replay_buffer(cfg)
    data = env.rollout(20, break_when_any_done=False).reshape(-1)
    rb.extend(data)
    transforms[1].observe(data["next", "observation"])  # what the collector postproc counted
    counts = transforms[1].counts.clone()
    relabel_storage(rb, transforms, chunk=7)
    stored = rb.storage[: len(rb)]
    with torch.no_grad():
        expected = 0.25 * clf.logit(stored["observation"]) + transforms[1].bonus(stored["next", "observation"])
    torch.testing.assert_close(stored["next", "reward"][..., 0], expected)
    assert torch.equal(transforms[1].counts, counts)  # reading bonuses never counts
    relabel_storage(rb, transforms)  # idempotent: the classifier reward overwrites, the bonus is added once
    torch.testing.assert_close(rb.storage[: len(rb)]["next", "reward"][..., 0], expected)


def test_hidden_rewards_reach_the_agent_on_top_of_the_learned_reward(builders):
    cfg = builders.resolve_config(_compose(["env=double_sided_maze", "preset=smoke"]))
    env = builders.make_env(cfg, batch_size=2, seed=0)
    clf = builders.make_classifier(cfg, env)
    transforms = builders.make_reward_transforms(cfg, clf, env)
    assert type(transforms[-1]).__name__ == "AddEnvRewardTransform"
    # Transitions that start inside a hidden-reward region: the env pays 1 there.
    hidden = env.layout.hidden_goals[0]
    td = env.reset()
    env._position[:] = torch.tensor(hidden)
    td["observation"] = env.observe(env._position.clone())
    td["action"] = torch.zeros(2, 2)
    data = env.step(td)
    assert bool((data["next", "reward"] >= 1).all())
    keep = KeepEnvRewardTransform()
    rb = builders.make_replay_buffer(cfg)
    rb.extend(keep(data.clone()))
    relabel_storage(rb, transforms)
    relabel_storage(rb, transforms)  # twice: the env reward is added once, from its stored copy
    stored = rb.storage[: len(rb)]
    with torch.no_grad():
        learned = clf.p_success(stored["observation"]).unsqueeze(-1)
    torch.testing.assert_close(stored["next", "reward"], learned + stored["next", "env_reward"])
    # Without the env flag nothing is added (the zigzag maze pays no hidden rewards).
    assert "AddEnvRewardTransform" not in [
        type(t).__name__ for t in builders.make_reward_transforms(_compose(["preset=smoke"]), clf, env)
    ]


@pytest.mark.slow  # end to end through the script
@pytest.mark.parametrize("baseline", ["mural", "vice_count"])
def test_smoke_run_with_refresh_placement(baseline, tmp_path):
    run_dir = tmp_path / "run"
    _run(
        [
            f"baseline={baseline}",
            "baseline.reward_placement=refresh",
            "preset=smoke",
            "logger=none",
            "num_threads=1",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
    )
    rows = _metrics(run_dir)
    assert rows[-1]["frames"] == 600 and rows[-1]["time/label"] > 0


@pytest.mark.slow  # end to end through the script
@pytest.mark.parametrize("logger", ["wandb", "tensorboard"])
def test_other_logger_backends(logger, tmp_path):
    run_dir = tmp_path / "run"
    _run(
        ["preset=smoke", f"logger={logger}", "num_threads=1", "collector.total_frames=400", f"hydra.run.dir={run_dir}"],
        cwd=tmp_path,
    )
    if logger == "wandb":
        assert any((run_dir / "wandb").glob("offline-run-*"))
    else:
        assert any((run_dir / "logs").rglob("events.out.tfevents.*"))


def test_resume_continues_steps_buffer_and_classifier(tmp_path):
    run_dir = tmp_path / "run"
    common = ["preset=smoke", "num_threads=1", "logger=none", f"hydra.run.dir={run_dir}", "eval.every_epochs=1"]
    _run([*common, "collector.total_frames=400"], cwd=tmp_path)
    first = load_checkpoint(run_dir / "checkpoint")
    assert first["frames"] == 400 and first["learners"]["classifier"]["num_fits"] == 2
    # "Interrupted" after 400 frames of a 600-frame run: resume finishes it.
    _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    state = load_checkpoint(run_dir / "checkpoint")
    rows = _metrics(run_dir)
    assert [r["frames"] for r in rows] == [200, 400, 600] and [r["epoch"] for r in rows] == [1, 2, 3]
    assert state["frames"] == 600 and state["epoch"] == 3 and state["learners"]["classifier"]["num_fits"] == 3
    stored = sorted(p.name for p in (latest_checkpoint(run_dir / "checkpoint") / "replay_buffer").rglob("*"))
    assert stored, "replay buffer dump missing"
    # The classifier was warm-started from the checkpoint, not re-initialised: its weights moved on from there.
    w0 = first["classifier"]["network.0.weight"]
    w1 = state["classifier"]["network.0.weight"]
    assert not torch.equal(w0, w1) and (w1 - w0).abs().max() < 0.5
    # Resuming a finished run does nothing.
    out = _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    assert "already complete" in out.stdout
    # Resuming with another update schedule is refused before anything is loaded.
    changed = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), *common, "collector.total_frames=800", "resume=true"]
        + ["optim.utd_ratio=0.5"],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, MUJOCO_GL="disable"),
    )
    assert changed.returncode != 0
    assert "resume=true with optim.utd_ratio=0.5, but the checkpoint" in changed.stderr
    assert "or optim.utd_ratio=0.05" in changed.stderr


@pytest.mark.slow  # end to end through the script
def test_sigkill_mid_epoch_then_resume_continues_from_the_checkpoint(builders, tmp_path):
    import re
    import signal
    import time

    run_dir = tmp_path / "run"
    common = [
        "preset=smoke",
        "num_threads=1",
        "logger=none",
        f"hydra.run.dir={run_dir}",
        "collector.total_frames=2400",
        "checkpoint.every_epochs=2",
        "eval.every_epochs=4",
    ]
    env = dict(os.environ, MUJOCO_GL="disable", RL_WARNINGS="0")
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), *common],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    metrics = run_dir / "metrics.jsonl"
    deadline = time.time() + 300
    try:
        # Kill it after epoch 5's metrics: the last checkpoint (epoch 4) is older than the metrics file.
        while time.time() < deadline and proc.poll() is None:
            if metrics.exists() and len(MetricsFile(metrics).rows()) >= 5:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    ckpt = latest_checkpoint(run_dir / "checkpoint")
    state = load_checkpoint(run_dir / "checkpoint")
    epoch, frames = state["epoch"], state["frames"]
    assert epoch % 2 == 0 and epoch >= 4 and frames == 200 * epoch
    rows_before = MetricsFile(metrics).rows()
    assert rows_before[-1]["epoch"] > epoch  # metrics past the checkpoint exist and must not be duplicated

    saved_buffer = builders.make_replay_buffer(_compose(["preset=smoke"]))
    load_checkpoint(run_dir / "checkpoint", saved_buffer)
    expected_buffer = training.buffer_digest(saved_buffer)

    out = _run([*common, "resume=true"], cwd=tmp_path)
    line = re.search(
        r"resumed from (\S+): epoch=(\d+) frames=(\d+) buffer=(\d+) buffer_digest=(\w+) "
        r"classifier_digest=(\w+)",
        out.stdout,
    )
    assert line, out.stdout[-2000:]
    assert line.group(1) == ckpt.name and int(line.group(2)) == epoch and int(line.group(3)) == frames
    assert int(line.group(4)) == frames  # every collected transition of the checkpoint, none of the lost epoch
    assert line.group(5) == expected_buffer  # ...with the checkpoint's content
    assert line.group(6) == training.state_digest(state["classifier"])
    rows = _metrics(run_dir)
    assert [r["epoch"] for r in rows] == list(range(1, 13)) and rows[-1]["frames"] == 2400


# Every classifier group with the baseline that uses it by default (its default placement): one smoke epoch pair,
# then a resume from the checkpoint that warm-starts the classifier from its saved state (weights, optimizer state,
# meta-NML's context, naive CNML's dataset, tabular counts).
CLASSIFIER_RUNS = {
    "meta_nml": ["baseline=mural"],
    "mle": ["baseline=vice"],
    "tabular": ["classifier=tabular"],
    # a 9 x 9 reward grid: naive CNML trains a network per node and label after every fit (4225 nodes at 64 bins)
    "naive_cnml": ["classifier=naive_cnml", "classifier.steps_per_query=5", "baseline.reward_cache=8"],
    "dynamical_distance": ["baseline=ddl"],
    "none": ["baseline=sac_sparse"],
}


def test_every_classifier_group_has_a_smoke_run():
    assert set(CLASSIFIER_RUNS) == set(CLASSIFIERS)


@pytest.mark.parametrize(
    "classifier",
    [c if c == "meta_nml" else pytest.param(c, marks=pytest.mark.slow) for c in sorted(CLASSIFIER_RUNS)],
)  # the default's end to end in the quick suite, every other classifier in the whole one
def test_smoke_epochs_and_resume_for_every_classifier(classifier, tmp_path):
    run_dir = tmp_path / "run"
    common = [
        *CLASSIFIER_RUNS[classifier],
        "preset=smoke",
        "num_threads=1",
        "logger=none",
        "eval.pictures=false",
        f"hydra.run.dir={run_dir}",
    ]
    _run([*common, "collector.total_frames=400"], cwd=tmp_path)
    first = load_checkpoint(run_dir / "checkpoint")
    _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    rows = _metrics(run_dir)
    assert [r["frames"] for r in rows] == [200, 400, 600]
    assert all(math.isfinite(r["sac/loss_qvalue"]) for r in rows[1:])
    if classifier != "none":
        state = load_checkpoint(run_dir / "checkpoint")["classifier"]
        assert set(state) == set(first["classifier"])
        # success classifiers carry their optimizer state and extra tensors; the distance network is weights only
        assert ("_extra_state" in state) == (classifier != "dynamical_distance")
        if classifier == "meta_nml":
            assert (
                state["_extra_state"]["optimizer"]["state"]
                and state["_extra_state"]["tensors"]["context_inputs"] is not None
            )


@pytest.mark.slow  # end to end through the script
def test_same_seed_same_metrics_on_cpu(tmp_path):
    def run(name):
        run_dir = tmp_path / name
        _run(["preset=smoke", "num_threads=1", "logger=none", "seed=3", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
        # Wall times and memory differ between runs; everything else must be bit-identical.
        return [{k: v for k, v in r.items() if not k.startswith(("time/", "sys/"))} for r in _metrics(run_dir)]

    first, second = run("a"), run("b")
    assert first == second and len(first) == 3 and "sac/loss_qvalue" in first[-1]
    third = _run(
        ["preset=smoke", "num_threads=1", "logger=none", "seed=4", f"hydra.run.dir={tmp_path / 'c'}"], cwd=tmp_path
    )
    del third
    other = [{k: v for k, v in r.items() if not k.startswith(("time/", "sys/"))} for r in _metrics(tmp_path / "c")]
    assert other != first  # the seed matters


def test_resume_checks_keys_a_checkpoint_predates(mural_script, builders):
    # A checkpoint written before a key existed ran as _BEFORE_THE_KEY says: resuming it with today's default query
    # draw (fixed) or loss (lean_sac) is refused; a run whose classifier has no query draw has none to match.
    old_mural = OmegaConf.create({"baseline": {"name": "mural"}, "classifier": {"name": "meta_nml"}, "optim": {}})
    today = builders.resolve_config(_compose(["baseline=mural"]))
    assert mural_script.resume_mismatch(today, old_mural) == ("optim.loss", "lean_sac", "sac")
    old_mural.optim.loss = "lean_sac"
    old_mural.optim.utd_ratio = today.optim.utd_ratio
    old_mural.env = {"name": today.env.name}
    assert mural_script.resume_mismatch(today, old_mural) == ("classifier.query_draw", "fixed", "resample")
    old_mural.classifier.query_draw = "fixed"
    assert mural_script.resume_mismatch(today, old_mural) is None
    vice = builders.resolve_config(_compose(["baseline=vice"]))
    old_vice = OmegaConf.create(
        {
            "baseline": {"name": "vice"},
            "classifier": {"name": vice.classifier.name},
            "env": {"name": vice.env.name},
            "optim": {"loss": vice.optim.loss, "utd_ratio": vice.optim.utd_ratio},
        }
    )
    assert "query_draw" not in vice.classifier and mural_script.resume_mismatch(vice, old_vice) is None


def test_resume_refuses_to_continue_an_ant_run_at_another_gear(mural_script, builders):
    # an ant checkpoint from before env.task_options ran at gymnasium's gear 150: today's ant (30) may not resume it
    today = builders.resolve_config(_compose(["env=ant_maze", "baseline=oracle"]))
    saved = OmegaConf.to_container(today, resolve=True)
    assert mural_script.resume_mismatch(today, OmegaConf.create(saved)) is None
    del saved["env"]["task_options"]
    gear = "env.task_options.actuator_gear"
    assert mural_script.resume_mismatch(today, OmegaConf.create(saved)) == (gear, 30.0, 150.0)
    at_150 = builders.resolve_config(_compose(["env=ant_maze", "baseline=oracle", f"{gear}=150"]))
    assert mural_script.resume_mismatch(at_150, OmegaConf.create(saved)) is None


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    env = dict(os.environ, MUJOCO_GL="disable")
    out = subprocess.run(
        [
            sys.executable,
            str(SCRIPT_DIR / "mural.py"),
            "preset=smoke",
            "resume=true",
            f"hydra.run.dir={tmp_path / 'none'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert out.returncode != 0 and "no checkpoint" in out.stderr


@pytest.mark.slow  # end to end through the script
def test_local_multirun_and_aggregate(tmp_path):
    sweep = tmp_path / "sweep"
    _run(
        [
            "-m",
            "preset=smoke",
            "num_threads=1",
            "logger=none",
            "classifier.lambda_dist=0.5,1",
            f"hydra.sweep.dir={sweep}",
        ],
        cwd=tmp_path,
    )
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "metrics.jsonl").exists())
    assert len(jobs) == 2 and jobs[0].name != jobs[1].name
    out = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "aggregate.py"), str(sweep)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "classifier.lambda_dist=0.5" in out.stdout and "classifier.lambda_dist=1" in out.stdout
    assert (sweep / "summary.md").exists() and (sweep / "learning_curves.png").exists()


@pytest.mark.parametrize("cell", [None, 0.25])
def test_negatives_cell_size_reaches_the_classifier_trainer(builders, cell):
    overrides = ["preset=smoke"] + ([f"classifier.negatives_cell_size={cell}"] if cell is not None else [])
    cfg = builders.resolve_config(_compose(overrides))
    env = builders.make_env(cfg, batch_size=1, seed=0)
    clf = builders.make_classifier(cfg, env)
    transforms = builders.make_reward_transforms(cfg, clf, env)
    task = builders.make_task(cfg)
    learners = builders.make_reward_learners(
        cfg, clf, transforms, builders.make_replay_buffer(cfg), task.goal_examples(8)
    )
    assert learners["classifier"].negatives_cell_size == cell


@pytest.mark.slow  # end to end through the script
def test_lean_sac_loss_trains_and_resumes(builders, tmp_path):
    """optim.loss=lean_sac: the script's smoke epochs with LeanSACLoss, a checkpoint and a resume that continues
    them; critics it cannot stack and a bad name are clear errors; the default picks it where it applies."""
    run_dir = tmp_path / "run"
    common = ["preset=smoke", "num_threads=1", "logger=none", "optim.loss=lean_sac", f"hydra.run.dir={run_dir}"]
    _run([*common, "collector.total_frames=400"], cwd=tmp_path)
    _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    rows = _metrics(run_dir)
    assert [r["frames"] for r in rows] == [200, 400, 600]
    assert all(math.isfinite(r["sac/loss_qvalue"]) and r["sac/alpha"] > 0 for r in rows)
    assert "target_weight_0" in load_checkpoint(run_dir / "checkpoint")["loss"]
    cfg = _compose(["optim.loss=lean_sac", "network.critic_layer_norm=true"])
    with pytest.raises(ValueError, match=r"optim.loss=lean_sac stacks critics .* use optim.loss=sac"):
        builders.make_loss(cfg, None, None)
    cfg = _compose(["optim.loss=td3"])
    with pytest.raises(ValueError, match=r"optim.loss must be 'auto', 'lean_sac', 'sac' or 'crossq', got 'td3'"):
        builders.make_loss(cfg, None, None)
    # The default (auto) is lean_sac where it applies and SACLoss where it cannot stack the critic.
    assert builders.resolve_config(_compose([])).optim.loss == "lean_sac"
    assert builders.resolve_config(_compose(["network.critic_layer_norm=true"])).optim.loss == "sac"
    assert builders.resolve_config(_compose(["network.fourier.learnable=true"])).optim.loss == "sac"
    # A run made with SACLoss resumes with it only: the default's LeanSACLoss is refused, naming the fix.
    sac_dir = tmp_path / "sac_run"
    sac_common = ["preset=smoke", "num_threads=1", "logger=none", f"hydra.run.dir={sac_dir}"]
    _run([*sac_common, "optim.loss=sac", "collector.total_frames=200"], cwd=tmp_path)
    refused = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), *sac_common, "collector.total_frames=400", "resume=true"],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, MUJOCO_GL="disable"),
    )
    assert refused.returncode != 0 and "or optim.loss=sac" in refused.stderr


@pytest.mark.slow  # end to end through the script
def test_crossq_loss_trains_and_resumes_in_phase(tmp_path):
    """optim.loss=crossq: the script's smoke epochs with CrossQLoss (no target networks, delayed actor steps), a
    checkpoint that saves the update count and the critic's running statistics, and a resume that continues."""
    run_dir = tmp_path / "run"
    common = ["preset=smoke", "num_threads=1", "logger=none", "optim.loss=crossq", f"hydra.run.dir={run_dir}"]
    _run([*common, "collector.total_frames=400"], cwd=tmp_path)
    state = load_checkpoint(run_dir / "checkpoint")
    assert state["num_updates"] == 20  # utd 0.05 x 200 frames, from the epoch that ends the random warm-up
    assert any(k.endswith("running_var") for k in state["loss"]) and not any(
        "target_qvalue" in k for k in state["loss"]
    )
    _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    rows = _metrics(run_dir)
    assert [r["frames"] for r in rows] == [200, 400, 600]
    assert all(math.isfinite(r["sac/loss_qvalue"]) and r["sac/alpha"] > 0 for r in rows)
    assert load_checkpoint(run_dir / "checkpoint")["num_updates"] == 30
