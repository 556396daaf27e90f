"""A dm_control manipulation goal task: ``manipulator``/``bring_ball`` through TorchRL's DMControlWrapper.

Not in the MURAL paper (the threshold is ours). dm_control starts 10% of its ``bring_ball`` episodes with the ball
already in the target; :class:`_BringBallFromAfar` (a subclass of dm_control's own task, three lines) re-draws
those starts, so that success at reset is false as on every other task.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, FlattenObservation, TransformedEnv

from torchrl_mural.envs.gym_tasks import SparseSuccessReward
from torchrl_mural.envs.tasks import DMCTask

__all__ = ["DMCManipulatorBringBallTask"]


def _bring_ball_env(seed: int, success_distance: float):
    """dm_control's ``manipulator.bring_ball`` builder with a task whose starts are never successes."""
    from dm_control.rl import control
    from dm_control.suite import manipulator

    class _BringBallFromAfar(manipulator.Bring):
        def initialize_episode(self, physics) -> None:
            super().initialize_episode(physics)
            while physics.site_distance("ball", "target_ball") < 2 * success_distance:
                super().initialize_episode(physics)

    physics = manipulator.Physics.from_xml_string(*manipulator.make_model(use_peg=False, insert=False))
    task = _BringBallFromAfar(use_peg=False, insert=False, fully_observable=True, random=seed)
    return control.Environment(physics, task, control_timestep=manipulator._CONTROL_TIMESTEP, time_limit=float("inf"))


class DMCManipulatorBringBallTask(DMCTask):
    """dm_control ``manipulator``/``bring_ball``: a planar 5-joint arm with a two-finger hand brings a ball to a target
    (a new target pose and start every episode).

    Observation (44): arm joint angles as (sin, cos) (16), arm joint velocities (8), touch sensors (5), hand pose (4),
    ball pose (x, z, cos, sin) (4), ball velocity (3), target pose (4). Action (5): dm_control's torques and grip.
    Success (ours): ball centre within 0.05 of the target centre (ball radius 0.022, target radius 0.02: the two
    overlap; dm_control's own reward is 1 within 0.01 and falls to 0.1 at 0.03). Episodes: 250 steps (2.5 s of
    dm_control's 10 ms control steps; dm_control's own limit is 10 s). Starts: dm_control's (random arm, target
    and ball, 10% ball in hand), re-drawn when the ball starts within 0.1 of the target. Goal examples: dm_control's
    own episode initialisation (a collision-free random arm and target), then the ball put within 0.03 of the target
    centre and every velocity zeroed, kept when collision-free; the observation of that simulator state. The
    env's reward is the sparse success indicator.

    Examples:
        >>> task = DMCManipulatorBringBallTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 44])
    """

    name = "dmc_manipulator_bring_ball"
    domain, task = "manipulator", "bring_ball"
    observation_keys = ("arm_pos", "arm_vel", "touch", "hand_pos", "object_pos", "object_vel", "target_pos")
    success_distance = 0.05
    max_episode_steps = 250
    object_slice, target_slice = slice(33, 35), slice(40, 42)

    def _make_base(self, seed: int) -> EnvBase:
        from torchrl.envs import DMControlWrapper

        env = DMControlWrapper(_bring_ball_env(seed, self.success_distance))
        env.set_seed(seed)
        return env

    def make_single_env(self, seed: int = 0) -> TransformedEnv:
        env = super().make_single_env(seed)
        # arm_pos is [8, 2] (sin, cos per joint): flat before the task keys are concatenated.
        env.insert_transform(0, FlattenObservation(-2, -1, in_keys=["arm_pos"]))
        env.append_transform(SparseSuccessReward())
        return env

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        delta = td.get("object_pos")[..., :2] - td.get("target_pos")[..., :2]
        return torch.linalg.vector_norm(delta.to(torch.float32), dim=-1, keepdim=True)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(obs[..., self.object_slice] - obs[..., self.target_slice], dim=-1)

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        import math

        import numpy as np
        from dm_control.suite import manipulator

        env = _bring_ball_env(int(torch.randint(2**31 - 1, (), generator=generator)), self.success_distance)
        physics, task = env.physics, env.task
        rows = []
        while len(rows) < n:
            with physics.reset_context():
                manipulator.Bring.initialize_episode(task, physics)  # dm_control's random arm and target
                target = physics.named.model.body_pos["target_ball", ["x", "z"]].copy()  # a child of the world
                r = 0.03 * math.sqrt(float(torch.rand((), generator=generator)))
                a = 2 * math.pi * float(torch.rand((), generator=generator))
                physics.named.data.qpos[["ball_x", "ball_z"]] = target + r * np.array([math.cos(a), math.sin(a)])
                physics.named.data.qvel[:] = 0.0
            if physics.data.ncon > 0:  # the ball inside the arm: not a state the simulator reaches
                continue
            obs = task.get_observation(physics)
            rows.append(
                torch.cat(
                    [
                        torch.as_tensor(np.asarray(obs[k]), dtype=torch.float32).reshape(-1)
                        for k in self.observation_keys
                    ]
                )
            )
        return torch.stack(rows)
