"""The MuJoCo goal tasks of issue 6 (metaworld Sawyer, gymnasium-robotics Ant maze and Adroit hand, dm_control
manipulator): specs, goal examples against the success predicate, success false at reset, the conf files, the
missing-extra error, and smoke runs of the training script with MURAL and VICE.

Needs the ``mujoco-tasks`` extra (metaworld, gymnasium-robotics) besides the test extra.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs.tasks import MUJOCO_TASKS, TASKS, available_tasks, get_task

REPO = Path(__file__).resolve().parents[1]
NAMES = sorted(MUJOCO_TASKS)
# name -> (policy observation dim, classifier input dim, action dim)
DIMS = {
    "sawyer_push": (5, 5, 2),
    "sawyer_door": (4, 4, 3),
    "sawyer_pick": (7, 7, 4),
    "ant_maze": (15, 15, 8),
    "hand_relocate": (39, 3, 30),
    "dmc_manipulator_bring_ball": (44, 44, 5),
}


def _script_helpers():
    """``_run`` and ``_metrics`` of the script tests (one helper for every smoke run of mural.py)."""
    path = REPO / "test" / "scripts" / "test_mural_script.py"
    spec = importlib.util.spec_from_file_location("_mural_script_tests", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module._run, module._metrics


def _classifier_key(task) -> str:
    return getattr(task, "classifier_key", "observation")


def test_every_issue_6_task_is_registered_and_configured():
    assert set(NAMES) == set(DIMS)
    assert set(available_tasks()) == set(TASKS) | set(MUJOCO_TASKS)
    for name in NAMES:
        cfg = yaml.safe_load((REPO / "conf" / "env" / f"{name}.yaml").read_text())
        task = get_task(name)
        assert cfg["kind"] == "task" and cfg["task"] == name == cfg["name"]
        assert cfg["max_episode_steps"] == task.max_episode_steps  # eval horizon == env truncation
        assert cfg["classifier_keys"] == [_classifier_key(task)] and cfg["distance_key"] == "goal_distance"


@pytest.mark.parametrize("name", NAMES)
def test_specs_dims_and_task_keys(name):
    task = get_task(name)
    obs_dim, clf_dim, act_dim = DIMS[name]
    env = task.make_env(2, seed=0)
    check_env_specs(env)
    assert env.action_spec.shape == (2, act_dim)
    td = env.rollout(3, break_when_any_done=False)
    nxt = td["next"]
    assert nxt["observation"].shape == (2, 3, obs_dim) and nxt["observation"].dtype == torch.float32
    clf_in = nxt[_classifier_key(task)]
    assert clf_in.shape == (2, 3, clf_dim) and clf_in.dtype == torch.float32
    # goal_distance is the task's distance read from the classifier's input, and success thresholds it
    torch.testing.assert_close(nxt["goal_distance"][..., 0], task.observation_distance(clf_in))
    assert torch.equal(nxt["success"], nxt["goal_distance"] < task.success_distance)
    # the env's own reward (sparse SAC's) is the success indicator
    assert torch.equal(nxt["reward"], nxt["success"].to(nxt["reward"].dtype))


@pytest.mark.parametrize("name", NAMES)
def test_goal_examples_satisfy_the_success_predicate_and_resets_do_not(name):
    task = get_task(name)
    examples = task.goal_examples(150, generator=torch.Generator().manual_seed(3))
    assert examples.shape == (150, DIMS[name][1]) and examples.dtype == torch.float32
    assert (task.observation_distance(examples) < task.success_distance).all()
    assert torch.isfinite(examples).all() and not torch.equal(examples[0], examples[1])
    assert task.goal_state().shape == (DIMS[name][1],)
    env = task.make_env(4, seed=1)
    reset = env.reset()
    assert not reset["success"].any()
    assert (reset["goal_distance"] >= task.success_distance).all()


def test_episodes_truncate_at_the_task_length():
    task = get_task("sawyer_push")
    env = task.make_env(1, seed=0)
    td = env.rollout(task.max_episode_steps + 5, break_when_any_done=True)
    assert td.shape[-1] == task.max_episode_steps == 100 and td["next", "truncated"][..., -1, 0].all()


@pytest.mark.parametrize("name", ["sawyer_push", "sawyer_door", "sawyer_pick"])
def test_sawyer_steps_never_compute_metaworlds_own_reward(name, monkeypatch):
    # metaworld's shaped reward raises on some states of our fixed starts (a negative caging margin); it is unused.
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    def boom(self, obs, action):
        raise AssertionError("metaworld's evaluate_state was called")

    task = get_task(name)
    monkeypatch.setattr(ALL_V3_ENVIRONMENTS[task.env_name], "evaluate_state", boom)
    task.make_env(1, seed=0).rollout(5)


def test_ant_maze_distance_is_in_the_papers_units():
    task = get_task("ant_maze")
    xy = torch.tensor([[-4.0, 4.0], [4.0, 4.0], [0.0, -4.0], [4.0, 0.0], [-4.0, -4.0]])
    # start -> goal: 20 gymnasium-robotics units around the wall's lower end (y = -2), x 1.25 = 25 as in the
    # authors' maze; same side of the wall: Manhattan; from below the wall's end: Manhattan too.
    expected = torch.tensor([(8 + 6 + 6), 0.0, (4 + 8), 4.0, (8 + 0 + 8)]) * 1.25
    torch.testing.assert_close(task.maze_distance(xy), expected)
    env = task.make_env(1, seed=0)
    torch.testing.assert_close(env.reset()["goal_distance"], torch.tensor([[25.0]]))


def test_ant_maze_motors_have_the_authors_gear_unless_told_otherwise():
    ant = get_task("ant_maze")._make_gym_env(0).unwrapped.ant_env
    assert ant.model.actuator_gear[:, 0].tolist() == [30.0] * 8
    strong = get_task("ant_maze", actuator_gear=150)._make_gym_env(0)
    strong.reset(seed=0)
    assert strong.unwrapped.ant_env.model.actuator_gear[:, 0].tolist() == [150.0] * 8
    # the gear reaches the dynamics: the joint torque of an action is gear x action
    weak = get_task("ant_maze")._make_gym_env(0)
    weak.reset(seed=0)
    for env, gear in ((weak, 30.0), (strong, 150.0)):
        env.step(np.full(8, 0.5, dtype=np.float32))
        np.testing.assert_allclose(env.unwrapped.ant_env.data.qfrc_actuator[6:], 0.5 * gear)


def test_the_env_config_passes_its_task_options_to_the_task():
    from hydra import compose, initialize_config_dir

    from torchrl_mural.builders.envs import make_task

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        default = compose(config_name="config", overrides=["env=ant_maze"])
        strong = compose(config_name="config", overrides=["env=ant_maze", "env.task_options.actuator_gear=150"])
        push = compose(config_name="config", overrides=["env=sawyer_push"])
    assert make_task(default).actuator_gear == 30.0 and make_task(strong).actuator_gear == 150.0
    assert "task_options" not in push.env and make_task(push).name == "sawyer_push"  # a task without options


@pytest.mark.parametrize(
    "options, match",
    [
        ({"actuator_gear": 0.0}, "actuator_gear must be a finite number > 0"),
        ({"actuator_gear": float("inf")}, "actuator_gear must be a finite number > 0"),
        ({"actuator_gear": "30"}, "actuator_gear must be a finite number > 0"),
        ({"actuator_gear": True}, "actuator_gear must be a finite number > 0"),
        ({"gear": 30.0}, r"takes no option 'gear' \(env.task_options in conf\); its options: \['actuator_gear'\]"),
    ],
)
def test_ant_maze_rejects_bad_options_by_name(options, match):
    with pytest.raises(ValueError, match=match):
        get_task("ant_maze", **options)
    assert get_task("ant_maze", actuator_gear=np.float32(20.0)).actuator_gear == 20.0  # any real number


def test_get_task_passes_options_to_a_constructor_that_takes_any_keyword(monkeypatch):
    class Configurable(TASKS["dmc_point_mass_easy"]):
        def __init__(self, **options) -> None:
            self.options = options

    monkeypatch.setitem(TASKS, "configurable", Configurable)
    assert get_task("configurable", name="x", size=2).options == {"name": "x", "size": 2}


def test_hand_relocate_classifier_sees_the_object_only():
    task = get_task("hand_relocate")
    env = task.make_env(1, seed=0)
    td = env.reset()
    state, obj = td["observation"][0], td["object_pos"][0]
    # the policy's state holds object - target (its last 3 entries); the classifier's input is the object itself
    torch.testing.assert_close(state[36:39] + torch.tensor(task.target), obj, atol=1e-5, rtol=0)


def test_a_missing_simulator_package_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "metaworld", None)  # import metaworld -> ImportError
    with pytest.raises(ImportError, match=r"pip install 'torchrl_mural\[mujoco-tasks\]'"):
        get_task("sawyer_push").make_env(1)
    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)
    with pytest.raises(ImportError, match="mujoco-tasks"):
        get_task("ant_maze").goal_examples(2)


def test_unknown_task_lists_the_new_tasks():
    with pytest.raises(ValueError, match="Unknown task 'sawyer_wipe'.*sawyer_push"):
        get_task("sawyer_wipe")


@pytest.mark.slow
@pytest.mark.parametrize("baseline", ["mural", "vice"])
@pytest.mark.parametrize("env", NAMES)
def test_smoke_run_of_the_script(env, baseline, tmp_path):
    run, metrics = _script_helpers()
    run_dir = tmp_path / "run"
    # preset=smoke, two epochs instead of three (evaluation and checkpoint at epoch 2) to keep 12 runs short.
    run(
        [
            f"env={env}",
            f"baseline={baseline}",
            "preset=smoke",
            "collector.total_frames=400",
            "logger=csv",
            "num_threads=1",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
    )
    rows = metrics(run_dir)
    assert [r["epoch"] for r in rows] == [1, 2] and rows[-1]["frames"] == 400
    last = rows[-1]
    for key in ("eval/success_rate", "eval/final_distance", "train/learned_reward", "classifier/p_success_goal"):
        assert key in last and math.isfinite(last[key]), key
