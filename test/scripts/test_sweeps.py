"""Sweeps on existing engines: the shipped Hydra launcher configs run 2 jobs, and one failing job does not stop the
other."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "sota-implementations" / "mural" / "mural.py"
CONF = REPO / "conf"


def _sweep(launcher_args, sweep_dir, cwd, timeout=600):
    env = dict(os.environ, MUJOCO_GL="disable", RL_WARNINGS="0", RAY_USAGE_STATS_ENABLED="0")
    # Job 0 is a normal smoke run; job 1 fails at start-up (frames_per_batch not a multiple of num_envs).
    args = [
        sys.executable,
        str(SCRIPT),
        "-m",
        *launcher_args,
        "preset=smoke",
        "logger=none",
        "num_threads=1",
        "collector.frames_per_batch=200,7",
        f"hydra.sweep.dir={sweep_dir}",
    ]
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _check_one_failed_one_finished(out, sweep_dir: Path):
    # The failure is reported (submitit keeps the job's traceback in its own log files).
    logs = out.stderr + "".join(p.read_text() for p in sweep_dir.glob(".submitit/*/*.err"))
    assert out.returncode != 0 and "must be a multiple of collector.num_envs" in logs
    ok = next(sweep_dir.glob("0_*"))
    rows = [json.loads(line) for line in (ok / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    failed = next(sweep_dir.glob("1_*"))
    assert not (failed / "metrics.jsonl").exists()


@pytest.mark.slow  # script runs through a launcher
def test_joblib_launcher_runs_two_jobs_and_survives_a_failure(tmp_path):
    out = _sweep(["hydra/launcher=joblib"], tmp_path / "sweep", tmp_path)
    assert "Joblib.Parallel" in out.stdout + out.stderr
    _check_one_failed_one_finished(out, tmp_path / "sweep")


@pytest.mark.slow  # script runs through a launcher
def test_ray_launcher_on_a_local_ray_instance(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    out = _sweep(["hydra/launcher=ray", "hydra.launcher.ray.init.num_cpus=2"], tmp_path / "sweep", tmp_path)
    assert "Ray Launcher is launching 2 jobs" in out.stdout + out.stderr
    _check_one_failed_one_finished(out, tmp_path / "sweep")


@pytest.mark.slow  # script runs through a launcher
def test_submitit_locally_and_the_slurm_config_composes(tmp_path):
    # No Slurm here: submitit's local executor runs the jobs through the same plugin; the Slurm config composes.
    out = _sweep(["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"], tmp_path / "sweep", tmp_path)
    _check_one_failed_one_finished(out, tmp_path / "sweep")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["hydra/launcher=submitit_slurm"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher") and cfg.hydra.launcher.gpus_per_node == 1
