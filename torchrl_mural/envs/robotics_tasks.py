"""The paper's Ant maze and dexterous-hand tasks on gymnasium-robotics 1.4.2 (AntMaze, Adroit relocate).

Both are thin ``gymnasium.Wrapper`` objects around the gymnasium-robotics env classes (built directly, no
``gym.make`` time limit: TorchRL's ``StepCounter`` truncates) that fix the goal and name the observation
components; TorchRL's :class:`~torchrl.envs.GymWrapper` turns them into TorchRL envs. The env's reward is the sparse
success indicator (:class:`~torchrl_mural.envs.gym_tasks.SparseSuccessReward`).
"""

from __future__ import annotations

import math
import numbers

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_mural.envs.gym_tasks import GymTask, require

__all__ = ["AntMazeTask", "HandRelocateTask", "ONE_WALL_MAZE"]

# The authors' one-wall maze as a gymnasium-robotics map (1 wall, 0 free, "r" start, "g" goal): a wall from the top
# down to one cell above the bottom row, start and goal on either side of it (a U-shaped route).
ONE_WALL_MAZE = [
    [1, 1, 1, 1, 1],
    [1, "r", 1, "g", 1],
    [1, 0, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
]


class AntMazeTask(GymTask):
    """Ant maze (the paper's ``Ant-MazeOneWallEnv``) on gymnasium-robotics ``AntMazeEnv`` with a one-wall map.

    Layout (:data:`ONE_WALL_MAZE`, gymnasium-robotics' 4-unit cells, centred at the origin): interior x, y in
    [-6, 6]; the wall covers x in [-2, 2] from the top down to y = -2, the gap below it is y in [-6, -2]. The ant
    starts at (-4, 4) (no position noise, as the authors' deterministic start), the goal is fixed at (4, 4).

    Observation (15, policy and classifier): torso xyz, torso quaternion, 8 joint angles (qpos[:15], the authors'
    ``state_observation``). Action (8): joint torques in [-1, 1] times ``actuator_gear`` (the authors' 30 by
    default; gymnasium's ant model has 150). Control: each step repeats the action 3 times (TorchRL ``frame_skip``:
    3 x 0.05 s = 0.15 s per step, the authors' control period).

    Goal distance: the authors' maze distance (|dx| plus the vertical detour around the wall's end), converted to
    the paper's units by the factor 25 / 20 = 1.25 (start-to-goal maze distance 20 here, 25 in the authors' maze), so
    that the appendix threshold applies unchanged: success when the maze distance < 5 paper units (4 here).
    Episodes: 400 steps (the authors'). Goal examples (the authors' generator, scaled by 1 / 1.25): the ant's start
    pose put at the goal with x += U(-1, 0.5), y += U(-2, 0.5), at rest, then 10 uniform-random action steps; the
    state after them, checked against the success predicate.

    Args:
        actuator_gear (float): the gear of all 8 motors (torque = gear x action). The authors' model has 30;
            gymnasium's 150 flips the ant on its back under random torques (docs/tasks.md), and the maze does not
            end an episode on a fall.

    Deviations: gymnasium's ant body (timestep 0.01, frame_skip 5) with the authors' gear instead of their "gear30
    small dt3" model; the maze's proportions (corridors 4 wide, gap 4 tall, wall 4 thick vs 5.75, 3 and 2.5);
    distances are reported in paper units.

    Examples:
        >>> task = AntMazeTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 15])
        >>> task.actuator_gear, AntMazeTask(actuator_gear=150).actuator_gear
        (30.0, 150.0)
    """

    name = "ant_maze"
    observation_keys = ("qpos",)  # (not "state": TorchRL's GymWrapper renames that key to "observation")
    success_distance = 5.0
    max_episode_steps = 400
    frame_skip = 3
    goal = (4.0, 4.0)
    wall_end = -2.0
    to_paper_units = 25.0 / 20.0

    def __init__(self, actuator_gear: float = 30.0) -> None:
        real = isinstance(actuator_gear, numbers.Real) and not isinstance(actuator_gear, bool)
        if not (real and math.isfinite(actuator_gear) and actuator_gear > 0):
            raise ValueError(f"actuator_gear must be a finite number > 0 (the authors' 30), got {actuator_gear!r}.")
        self.actuator_gear = float(actuator_gear)

    def _make_gym_env(self, seed: int):
        gym = require("gymnasium")
        require("gymnasium_robotics")
        from gymnasium_robotics.envs.maze.ant_maze_v5 import AntMazeEnv

        gear = self.actuator_gear

        class _Wrapper(gym.Wrapper):
            def __init__(self) -> None:
                env = AntMazeEnv(maze_map=ONE_WALL_MAZE, continuing_task=True, reset_target=False)
                env.position_noise_range = 0.0  # deterministic start and goal (cell centres)
                env.ant_env.model.actuator_gear[:, 0] = gear
                super().__init__(env)
                self.observation_space = gym.spaces.Dict(
                    {
                        "qpos": gym.spaces.Box(-np.inf, np.inf, (15,), dtype=np.float64),
                        "qvel": gym.spaces.Box(-np.inf, np.inf, (14,), dtype=np.float64),
                    }
                )

            def observe(self):
                data = self.env.unwrapped.ant_env.data
                return {"qpos": data.qpos[:15].copy(), "qvel": data.qvel[:14].copy()}

            def reset(self, *, seed: int | None = None, options: dict | None = None):
                self.env.reset(seed=seed)
                return self.observe(), {}

            def step(self, action):
                self.env.step(np.asarray(action, dtype=np.float32))
                return self.observe(), 0.0, False, False, {}

        return _Wrapper()

    def maze_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """The maze distance ``[...]`` (paper units) from torso xy ``[..., 2]`` (gymnasium-robotics units) to the
        goal."""
        x, y = xy[..., 0], xy[..., 1]
        gx, gy = self.goal
        opposite = (x < 0) != (gx < 0)  # the wall stands on x = 0: the route goes around its lower end
        low = torch.minimum(torch.minimum(y, torch.full_like(y, gy)), torch.full_like(y, self.wall_end))
        vertical = torch.where(opposite, (y - low) + (gy - low), (y - gy).abs())
        return ((x - gx).abs() + vertical) * self.to_paper_units

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        return self.maze_distance(td.get("qpos")[..., :2].to(torch.float32)).unsqueeze(-1)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return self.maze_distance(obs[..., :2])

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        env = self._make_gym_env(0)
        env.reset(seed=0)
        ant = env.unwrapped.ant_env
        rows = []
        while len(rows) < n:
            qpos = ant.init_qpos.copy()
            u = torch.rand(2, generator=generator).numpy()
            qpos[0] = self.goal[0] + (u[0] * 1.5 - 1.0) / self.to_paper_units
            qpos[1] = self.goal[1] + (u[1] * 2.5 - 2.0) / self.to_paper_units
            ant.set_state(qpos, np.zeros_like(ant.init_qvel))
            for _ in range(10 * self.frame_skip):  # 10 env steps of one uniform action each
                if _ % self.frame_skip == 0:
                    action = (torch.rand(8, generator=generator) * 2 - 1).numpy().astype(np.float32)
                obs, *_ = env.step(action)
            state = torch.as_tensor(obs["qpos"], dtype=torch.float32)
            if float(self.observation_distance(state)) < self.success_distance:
                rows.append(state)
        return torch.stack(rows)


class HandRelocateTask(GymTask):
    """Dexterous hand relocation on gymnasium-robotics ``AdroitHandRelocate-v1`` (the paper's hand env was never
    released: this is the closest maintained task, a 24-DoF Shadow hand on a 6-DoF arm moving a ball).

    Observation for the policy (39): Adroit's full state (30 arm and hand joint angles, palm-to-object,
    palm-to-target, object-to-target). Observation for the classifier (3, key ``"object_pos"``, ``classifier_keys:
    [object_pos]`` in conf): the ball's position only, the paper's privileged classifier input. Action (30): Adroit's
    normalised joint targets. Start: Adroit's reset (hand at rest, ball xy ~ U([-0.15, 0.15] x [-0.15, 0.3]) on the
    table). Goal (fixed, the centre of Adroit's target box): the ball at (0, 0, 0.25). Success (appendix): ball L2 to
    the target < 0.06. Episodes: 200 steps (Adroit's). Goal examples (in the classifier's space): the ball's joints set
    in the simulator so that it lies within 0.05 of the target (uniform in the ball), its position read after forward
    kinematics.

    Deviations: Adroit's hand (24 DoF + 6 arm DoF, 30 actions) instead of the paper's 16-DoF hand; a fixed target
    (Adroit draws one per episode), needed because the classifier sees the object only; the target is in the air
    (Adroit's) rather than on the table.

    Examples:
        >>> task = HandRelocateTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 3])
    """

    name = "hand_relocate"
    observation_keys = ("adroit_obs",)
    classifier_key = "object_pos"
    success_distance = 0.06
    max_episode_steps = 200
    target = (0.0, 0.0, 0.25)

    def _make_gym_env(self, seed: int):
        gym = require("gymnasium")
        require("gymnasium_robotics")
        import mujoco
        from gymnasium_robotics.envs.adroit_hand.adroit_relocate import AdroitHandRelocateEnv

        target = np.asarray(self.target, dtype=np.float64)

        class _Wrapper(gym.Wrapper):
            def __init__(self) -> None:
                super().__init__(AdroitHandRelocateEnv())
                self.observation_space = gym.spaces.Dict(
                    {
                        "adroit_obs": gym.spaces.Box(-np.inf, np.inf, (39,), dtype=np.float64),
                        "object_pos": gym.spaces.Box(-np.inf, np.inf, (3,), dtype=np.float64),
                    }
                )

            def observe(self):
                env = self.env.unwrapped
                return {"adroit_obs": env._get_obs().copy(), "object_pos": env.data.xpos[env.obj_body_id].copy()}

            def reset(self, *, seed: int | None = None, options: dict | None = None):
                self.env.reset(seed=seed)
                env = self.env.unwrapped
                env.model.site_pos[env.target_obj_site_id] = target  # the fixed goal replaces Adroit's draw
                mujoco.mj_forward(env.model, env.data)
                return self.observe(), {}

            def step(self, action):
                self.env.step(np.asarray(action, dtype=np.float64))
                return self.observe(), 0.0, False, False, {}

        return _Wrapper()

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        return self.observation_distance(td.get("object_pos").to(torch.float32)).unsqueeze(-1)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        """Distance from the classifier's input (the ball's position ``[..., 3]``) to the target."""
        return torch.linalg.vector_norm(obs - torch.tensor(self.target, dtype=obs.dtype), dim=-1)

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        import mujoco

        env = self._make_gym_env(0)
        env.reset(seed=0)
        adroit = env.unwrapped
        body = adroit.model.body_pos[adroit.obj_body_id].copy()
        rows = []
        for _ in range(n):
            direction = torch.randn(3, generator=generator)
            radius = 0.05 * float(torch.rand((), generator=generator)) ** (1 / 3)
            pos = np.asarray(self.target) + radius * (direction / direction.norm()).numpy()
            qpos = adroit.data.qpos.copy()
            qpos[-6:-3] = pos - body  # the ball's slide joints are offsets from its body position
            qpos[-3:] = 0.0
            adroit.set_state(qpos, np.zeros_like(adroit.data.qvel))
            mujoco.mj_forward(adroit.model, adroit.data)
            rows.append(torch.as_tensor(adroit.data.xpos[adroit.obj_body_id].copy(), dtype=torch.float32))
        return torch.stack(rows)
