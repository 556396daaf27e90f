"""dm_control goal tasks: specs, the success predicate on goal examples and at reset, and truncation."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs.tasks import TASKS, get_task


@pytest.mark.parametrize("name", sorted(TASKS))
def test_check_env_specs_and_task_keys(name):
    task = get_task(name)
    env = task.make_env(2, seed=0)
    check_env_specs(env)
    td = env.rollout(4, break_when_any_done=False)
    d = len(task.observation_keys) * 2
    assert td["next", "observation"].shape == (2, 4, d) and td["next", "observation"].dtype == torch.float32
    # goal_distance is the task's distance, and success thresholds it
    torch.testing.assert_close(
        td["next", "goal_distance"][..., 0], task.observation_distance(td["next", "observation"])
    )
    assert torch.equal(td["next", "success"], td["next", "goal_distance"] < task.success_distance)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_goal_examples_satisfy_the_success_predicate_and_resets_do_not(name):
    task = get_task(name)
    examples = task.goal_examples(150, generator=torch.Generator().manual_seed(3))
    assert examples.shape == (150, len(task.observation_keys) * 2)
    assert (task.observation_distance(examples) < task.success_distance).all()
    assert not torch.equal(examples[0], examples[1])  # not one state repeated
    env = task.make_env(16, seed=1)
    reset = env.reset()
    assert not reset["success"].any()


def test_episodes_truncate_at_the_task_length():
    task = get_task("dmc_point_mass_easy")
    env = task.make_env(1, seed=0)
    td = env.rollout(task.max_episode_steps + 5, break_when_any_done=True)
    assert td.shape[-1] == task.max_episode_steps and td["next", "truncated"][..., -1, 0].all()


def test_unknown_task_is_a_clear_error():
    with pytest.raises(ValueError, match="Unknown task 'moon'"):
        get_task("moon")
