"""The MURAL training script: Hydra composition of every choice, smoke runs, resume, multirun and aggregation."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[2]
SCRIPT_DIR = REPO / "sota-implementations" / "mural"
CONF = REPO / "conf"

ENVS = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
CLASSIFIERS = sorted(p.stem for p in (CONF / "classifier").glob("*.yaml"))
BASELINES = sorted(p.stem for p in (CONF / "baseline").glob("*.yaml"))
PRESETS = sorted(p.stem for p in (CONF / "preset").glob("*.yaml"))


@pytest.fixture(scope="module")
def utils():
    sys.path.insert(0, str(SCRIPT_DIR))
    try:
        import utils as script_utils

        yield script_utils
    finally:
        sys.path.remove(str(SCRIPT_DIR))


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=overrides)


def test_public_names_of_the_contract():
    assert {"zigzag_maze", "spiral_maze", "double_sided_maze", "shuffled_zigzag_maze"} <= set(ENVS)
    assert {"meta_nml", "mle", "naive_cnml", "tabular"} <= set(CLASSIFIERS)
    assert "mural" in BASELINES and {"smoke", "cpu", "paper"} <= set(PRESETS)


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("classifier", CLASSIFIERS)
@pytest.mark.parametrize("baseline", BASELINES)
def test_every_combination_composes_and_builds(utils, env, classifier, baseline):
    cfg = _compose([f"env={env}", f"classifier={classifier}", f"baseline={baseline}", "preset=smoke"])
    assert cfg.env.name == env and cfg.classifier.name == classifier and cfg.baseline.name == baseline
    train_env = utils.make_env(cfg, batch_size=2, seed=0)
    clf = utils.make_classifier(cfg, train_env)
    transform = utils.make_reward_transform(cfg, clf)
    assert transform is not None


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_presets_resolve(preset):
    cfg = _compose([f"preset={preset}", "env=spiral_maze"])
    from omegaconf import OmegaConf

    resolved = OmegaConf.to_container(cfg, resolve=True)
    if preset == "paper":
        assert resolved["classifier"]["hidden_sizes"] == [2048, 2048]
        assert resolved["optim"]["batch_size"] == 1024 and resolved["collector"]["total_frames"] == 1_000_000
    else:
        assert resolved["classifier"]["hidden_sizes"] == [512, 512]


def _run(args, cwd, timeout=600):
    env = dict(os.environ, MUJOCO_GL="disable", RL_WARNINGS="0")
    out = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-5000:]
    return out


def _metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("env", ENVS)
def test_smoke_run_every_env(env, tmp_path):
    run_dir = tmp_path / "run"
    # From another working directory: the script finds its configs by itself.
    _run([f"env={env}", "preset=smoke", "logger=csv", "num_threads=1", f"hydra.run.dir={run_dir}"], cwd=tmp_path)
    rows = _metrics(run_dir)
    assert [r["epoch"] for r in rows] == [1, 2, 3] and rows[-1]["frames"] == 600
    last = rows[-1]
    for key in ("eval/success_rate", "eval/final_distance", "train/learned_reward", "classifier/p_success_goal",
                "time/collect", "time/label", "time/classifier_train", "time/sac_update", "time/eval", "sac/loss_qvalue"):
        assert key in last, key
    assert sorted(p.name for p in (run_dir / "pictures").iterdir()) == ["epoch_0002.png", "epoch_0003.png"]
    assert (run_dir / "checkpoint" / "state.pt").exists()
    assert any((run_dir / "logs").rglob("*.csv"))


@pytest.mark.parametrize("logger", ["wandb", "tensorboard"])
def test_other_logger_backends(logger, tmp_path):
    run_dir = tmp_path / "run"
    _run(["preset=smoke", f"logger={logger}", "num_threads=1", "collector.total_frames=400", f"hydra.run.dir={run_dir}"],
         cwd=tmp_path)
    if logger == "wandb":
        assert any((run_dir / "wandb").glob("offline-run-*"))
    else:
        assert any((run_dir / "logs").rglob("events.out.tfevents.*"))


def test_resume_continues_steps_buffer_and_classifier(tmp_path):
    run_dir = tmp_path / "run"
    common = ["preset=smoke", "num_threads=1", "logger=none", f"hydra.run.dir={run_dir}", "eval.every_epochs=1"]
    _run([*common, "collector.total_frames=400"], cwd=tmp_path)
    first = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    assert first["frames"] == 400 and first["trainer"]["num_fits"] == 2
    # "Interrupted" after 400 frames of a 600-frame run: resume finishes it.
    _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    rows = _metrics(run_dir)
    assert [r["frames"] for r in rows] == [200, 400, 600] and [r["epoch"] for r in rows] == [1, 2, 3]
    assert state["frames"] == 600 and state["epoch"] == 3 and state["trainer"]["num_fits"] == 3
    stored = sorted(p.name for p in (run_dir / "checkpoint" / "replay_buffer").rglob("*"))
    assert stored, "replay buffer dump missing"
    # The classifier was warm-started from the checkpoint, not re-initialised: its weights moved on from there.
    w0 = first["classifier"]["module"]["network.0.weight"]
    w1 = state["classifier"]["module"]["network.0.weight"]
    assert not torch.equal(w0, w1) and (w1 - w0).abs().max() < 0.5
    # Resuming a finished run does nothing.
    out = _run([*common, "collector.total_frames=600", "resume=true"], cwd=tmp_path)
    assert "already complete" in out.stdout


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    env = dict(os.environ, MUJOCO_GL="disable")
    out = subprocess.run(
        [sys.executable, str(SCRIPT_DIR / "mural.py"), "preset=smoke", "resume=true", f"hydra.run.dir={tmp_path / 'none'}"],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert out.returncode != 0 and "no checkpoint" in out.stderr


def test_local_multirun_and_aggregate(tmp_path):
    sweep = tmp_path / "sweep"
    _run(["-m", "preset=smoke", "num_threads=1", "logger=none", "classifier.lambda_dist=0.5,1",
          f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "metrics.jsonl").exists())
    assert len(jobs) == 2 and jobs[0].name != jobs[1].name
    out = subprocess.run([sys.executable, str(SCRIPT_DIR / "aggregate.py"), str(sweep)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "classifier.lambda_dist=0.5" in out.stdout and "classifier.lambda_dist=1" in out.stdout
    assert (sweep / "summary.md").exists() and (sweep / "learning_curves.png").exists()
