"""PointMazeEnv: specs, dynamics invariants, batching, seeding, partial resets, shuffled mode, goal examples."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings, strategies as st
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_mural.envs import MazeLayout, PointMazeEnv, available_layouts
from torchrl_mural.envs.geometry import segment_hits_boxes
from torchrl_mural.plotting import draw_maze, save_figure

REPO = Path(__file__).resolve().parents[2]
LAYOUTS = ["zigzag", "spiral", "double_sided", "open"]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shuffled", [False, True])
@pytest.mark.parametrize("batch_size", [(), (3,), (2, 2)])
def test_check_env_specs(layout, shuffled, batch_size):
    env = PointMazeEnv(layout, batch_size=batch_size, shuffled_grid=shuffled, seed=0)
    check_env_specs(env)


def test_check_env_specs_with_hidden_rewards_and_common_transforms():
    env = PointMazeEnv("double_sided", batch_size=(4,), hidden_rewards=True, seed=0)
    check_env_specs(env)
    check_env_specs(TransformedEnv(env, Compose(InitTracker(), StepCounter(20, step_count_key="t"), RewardSum())))


def test_unknown_layout_lists_available():
    with pytest.raises(ValueError, match="available layouts.*zigzag"):
        PointMazeEnv("labyrinth")


def test_custom_layout_from_segments():
    layout = MazeLayout("corridor", walls=[((0.0, -4.0), (0.0, 2.0))], start=(-3.0, -3.0), goal=(3.0, -3.0))
    env = PointMazeEnv(layout, batch_size=(2,))
    check_env_specs(env)
    assert env.maze_distance(torch.tensor([-3.0, -3.0])) > 6.0  # must go over the wall, not under it
    with pytest.raises(ValueError, match="axis-aligned"):
        MazeLayout("bad", walls=[((0.0, 0.0), (1.0, 1.0))], start=(-3.0, -3.0), goal=(3.0, 3.0))
    with pytest.raises(ValueError, match="inside a wall"):
        MazeLayout("bad", walls=[((0.0, -4.0), (0.0, 4.0))], start=(0.0, 0.0), goal=(3.0, 3.0))


def _box_interiors(env):
    return env._boxes.to(torch.float64)


@settings(max_examples=40, deadline=None)
@given(
    layout=st.sampled_from(["zigzag", "spiral", "double_sided"]),
    actions=st.lists(
        st.tuples(st.sampled_from([-3.0, -1.0, -0.7, 0.0, 0.3, 1.0, 3.0]), st.floats(-1.5, 1.5, allow_subnormal=False)),
        min_size=1,
        max_size=60,
    ),
    batch=st.integers(1, 4),
)
def test_random_actions_never_enter_or_cross_walls(layout, actions, batch):
    env = PointMazeEnv(layout, batch_size=(batch,), seed=0)
    env.reset()
    boxes = _box_interiors(env)
    for ax, ay in actions:
        # Each env gets a different mix, including full-speed diagonals and out-of-range actions.
        action = torch.tensor([[ax, ay], [ay, ax], [-ax, ay], [ax, -ay]][:batch], dtype=torch.float32)
        before = env._position.to(torch.float64).clone()
        env.step(TensorDict({"action": action}, batch_size=(batch,)))
        after = env._position.to(torch.float64)
        assert env.is_in_wall(after.float()).logical_not().all()
        assert not segment_hits_boxes(before, after, boxes, margin=1e-5).any()
        assert (after.abs() <= 4.0).all()
        assert ((after - before).abs() <= 0.5 + 1e-6).all()


def test_full_speed_into_corners_everywhere():
    """A dense sweep: start from many free points and push at full speed in the 8 compass directions."""
    env = PointMazeEnv("spiral")
    gen = torch.Generator().manual_seed(1)
    start = torch.rand(4000, 2, generator=gen) * 8 - 4
    start = start[~env.is_in_wall(start)]
    boxes = env._boxes
    from torchrl_mural.envs.geometry import move_with_walls

    for dx in (-0.5, 0.0, 0.5):
        for dy in (-0.5, 0.0, 0.5):
            pos = start
            for _ in range(5):
                new = move_with_walls(pos, torch.tensor([dx, dy]).expand_as(pos), boxes, 4.0)
                assert not env.is_in_wall(new).any()
                assert not segment_hits_boxes(pos.double(), new.double(), boxes.double(), margin=1e-5).any()
                pos = new


def test_truncation_not_termination():
    env = PointMazeEnv("zigzag", batch_size=(2,), seed=0)
    td = env.rollout(100, break_when_any_done=False)
    assert not td["next", "terminated"].any()
    assert td["next", "truncated"][:, -1].all() and not td["next", "truncated"][:, :-1].any()
    assert torch.equal(td["next", "done"], td["next", "truncated"])


def test_batched_rollout_equals_per_env_rollouts():
    gen = torch.Generator().manual_seed(3)
    actions = torch.rand(5, 40, 2, generator=gen) * 2 - 1
    batched = PointMazeEnv("zigzag", batch_size=(5,), seed=0)
    batched.reset()
    traj = []
    for t in range(40):
        out = batched.step(TensorDict({"action": actions[:, t]}, batch_size=(5,)))
        traj.append(out["next", "position"])
    traj = torch.stack(traj, 1)
    for i in range(5):
        single = PointMazeEnv("zigzag", seed=0)
        single.reset()
        for t in range(40):
            out = single.step(TensorDict({"action": actions[i, t]}, batch_size=()))
            assert torch.equal(out["next", "position"], traj[i, t])


def test_same_seed_same_rollout_and_seed_changes_noisy_starts():
    def run(seed):
        env = PointMazeEnv("open", batch_size=(4,), start_noise=0.5, seed=seed)
        torch.manual_seed(seed)  # rollout's random actions come from the global RNG, as in TorchRL
        return env.rollout(20)["next", "position"]

    assert torch.equal(run(1), run(1))
    assert not torch.equal(run(1), run(2))


def test_partial_reset_only_resets_masked_envs():
    env = PointMazeEnv("open", batch_size=(4,), seed=0)
    env.reset()
    for _ in range(5):
        last = env.step(TensorDict({"action": torch.ones(4, 2)}, batch_size=(4,)))["next"]
    moved = env._position.clone()
    mask = torch.tensor([[True], [False], [True], [False]])
    # TorchRL merges a partial reset into the tensordict it is given, as step_and_maybe_reset does.
    out = env.reset(last.exclude("reward", "done", "terminated", "truncated").set("_reset", mask))
    start = torch.tensor(env.layout.start)
    for i, reset in enumerate(mask.flatten().tolist()):
        expected = start if reset else moved[i]
        assert torch.equal(env._position[i], expected) and torch.equal(out["position"][i], expected)
    assert out["step_count"].flatten().tolist() == [0, 5, 0, 5]
    assert env._step_count.flatten().tolist() == [0, 5, 0, 5]


def test_success_and_sparse_reward_at_goal():
    env = PointMazeEnv("open", batch_size=(1,), seed=0)
    env.reset()
    env._position = torch.tensor([[2.8, 2.8]])
    out = env.step(TensorDict({"action": torch.tensor([[0.4, 0.4]])}, batch_size=(1,)))
    assert out["next", "success"].item() and out["next", "reward"].item() == 1.0
    assert out["next", "maze_distance"].item() == pytest.approx(0.0, abs=1e-5)


def test_hidden_rewards_reach_the_agent_only_when_enabled():
    for enabled, expected in ((True, 1.0), (False, 0.0)):
        env = PointMazeEnv("double_sided", batch_size=(1,), hidden_rewards=enabled, seed=0)
        env.reset()
        env._position = torch.tensor([[3.25, 0.1]])
        out = env.step(TensorDict({"action": torch.zeros(1, 2)}, batch_size=(1,)))
        assert out["next", "reward"].item() == expected
    with pytest.raises(ValueError, match="hidden"):
        PointMazeEnv("zigzag", hidden_rewards=True)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shuffled", [False, True])
def test_goal_examples_satisfy_success(layout, shuffled):
    env = PointMazeEnv(layout, shuffled_grid=shuffled)
    gen = torch.Generator().manual_seed(0)
    pos = env.goal_example_positions(150, generator=gen)
    assert pos.shape == (150, 2)
    assert (env.maze_distance(pos) < env.layout.success_distance).all()
    assert not env.is_in_wall(pos).any()
    if env.layout.goal_example_low is None:
        assert (torch.linalg.vector_norm(pos - torch.tensor(env.layout.goal), dim=-1) <= 0.05 + 1e-6).all()
    examples = env.goal_examples(150, generator=torch.Generator().manual_seed(0))
    assert torch.equal(examples, env.observe(pos))


def test_shuffled_grid_is_a_bijection_shared_across_instances():
    env = PointMazeEnv("zigzag", shuffled_grid=True, shuffle_seed=7)
    width = 0.5
    centres = torch.stack(
        torch.meshgrid(
            torch.arange(16) * width - 4 + width / 2, torch.arange(16) * width - 4 + width / 2, indexing="ij"
        ),
        -1,
    ).reshape(-1, 2)
    obs = env.observe(centres)
    assert len({tuple(o) for o in obs.tolist()}) == 256
    assert set(obs.flatten().tolist()) <= {(k - 8) * 0.5 for k in range(16)}
    # Points of one cell share the observation; the permutation is not the identity.
    assert torch.equal(env.observe(centres + 0.2), obs)
    assert not torch.equal(obs, PointMazeEnv("zigzag").observe(centres - width / 2))
    # The training env, an eval env and the goal-example env built with the same seed agree.
    other = PointMazeEnv("zigzag", shuffled_grid=True, shuffle_seed=7, batch_size=(3,))
    assert torch.equal(other.observe(centres), obs)
    assert not torch.equal(PointMazeEnv("zigzag", shuffled_grid=True, shuffle_seed=8).observe(centres), obs)


def test_shuffled_rollout_observes_shuffled_cells():
    env = PointMazeEnv("zigzag", shuffled_grid=True, batch_size=(2,), seed=0)
    td = env.rollout(10)
    assert torch.equal(td["next", "observation"], env.observe(td["next", "position"]))


def test_draw_maze_writes_png(tmp_path):
    env = PointMazeEnv("double_sided", batch_size=(3,), seed=0)
    td = env.rollout(30)
    ax = draw_maze(
        "double_sided",
        goal_examples=env.goal_example_positions(20),
        trajectories=td["next", "position"],
        heatmap=env.maze_distance,
        heatmap_resolution=40,
    )
    path = save_figure(ax, tmp_path / "maze.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="heatmap"):
        draw_maze("zigzag", heatmap=torch.zeros(3))


def test_layout_registry_has_the_paper_mazes():
    assert {"zigzag", "spiral", "double_sided", "open"} <= set(available_layouts())


def test_maze_demo_script(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(REPO / "sota-implementations/mural/maze_demo.py"),
            "--out",
            str(tmp_path),
            "--num-envs",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "zigzag_layout.png").exists() and (tmp_path / "zigzag_rollout.png").exists()


@pytest.mark.parametrize("layout", ["zigzag", "spiral"])
def test_task_example_radius_spreads_examples_over_the_success_region(layout):
    from torchrl_mural.envs import PointMazeTask

    env = PointMazeEnv(layout)
    goal = torch.tensor(env.layout.goal)
    task = PointMazeTask(layout, goal_example_radius=0.5)
    task.goal_examples(300, generator=torch.Generator().manual_seed(0))
    pos = task.example_positions
    radius = torch.linalg.vector_norm(pos - goal, dim=-1)
    assert (env.maze_distance(pos) < 0.5).all() and not env.is_in_wall(pos).any()
    assert radius.max() > 0.4 and radius.median() > 0.2  # spread over the region, not the authors' 0.05 disc
    default = PointMazeTask(layout)
    default.goal_examples(300, generator=torch.Generator().manual_seed(0))
    assert torch.linalg.vector_norm(default.example_positions - goal, dim=-1).max() <= 0.05 + 1e-6
    # The envs a task makes are unchanged by the example radius.
    torch.manual_seed(0)
    a = task.make_env(2, seed=3).rollout(5)
    torch.manual_seed(0)
    b = default.make_env(2, seed=3).rollout(5)
    assert torch.equal(a["next", "observation"], b["next", "observation"])


@pytest.mark.parametrize("radius, match", [(0.0, r"\(0, 0.5\]"), (0.8, r"\(0, 0.5\]"), (True, "number")])
def test_task_example_radius_rejects_bad_values(radius, match):
    from torchrl_mural.envs import PointMazeTask

    with pytest.raises(ValueError, match=match):
        PointMazeTask("zigzag", goal_example_radius=radius)


def test_task_example_radius_is_refused_for_box_layouts():
    from torchrl_mural.envs import PointMazeTask

    for radius in (0.3, 5.0):
        with pytest.raises(ValueError, match="box"):
            PointMazeTask("double_sided", goal_example_radius=radius)


def test_task_visit_metrics_split_states_at_the_start_on_the_hidden_reward_maze():
    from torchrl_mural.envs import PointMazeTask

    task = PointMazeTask("double_sided")  # start (0, 0): examples on the left, hidden rewards on the right
    positions = torch.tensor([[-3.0, 3.0], [-0.5, 0.0], [0.0, 1.0], [3.25, 0.0]])
    shares = task.visit_metrics(TensorDict({"position": positions}, [4]))
    # the state level with the start is on neither side; (3.25, 0) is the centre of the middle hidden reward
    assert shares == {"left_share": 0.5, "right_share": 0.25, "hidden_share": 0.25}
    # A batch of [envs, steps] counts every state once.
    shares = task.visit_metrics(TensorDict({"position": positions.reshape(2, 2, 2)}, [2, 2]))
    assert shares == {"left_share": 0.5, "right_share": 0.25, "hidden_share": 0.25}
    assert PointMazeTask("zigzag").visit_metrics(TensorDict({"position": positions}, [4])) == {}  # no hidden rewards
    # Shares of complementary sides sum to at most 1 (float32 means of 34 and 66 of 100 states sum to 1 + 3e-8).
    split = torch.cat([torch.tensor([[-3.0, 3.0]]).expand(34, 2), torch.tensor([[3.0, 3.0]]).expand(66, 2)])
    shares = task.visit_metrics(TensorDict({"position": split}, [100]))
    assert (shares["left_share"], shares["right_share"]) == (0.34, 0.66)
    assert shares["left_share"] + shares["right_share"] <= 1
