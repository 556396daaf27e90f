"""Goal-reaching tasks on maintained simulators, with the success-example interface of the point mazes.

A :class:`GoalTask` builds a TorchRL env whose outputs carry three keys, written by :class:`GoalTaskTransform`:

* ``"observation"``: the task's state for the policy and the classifier (float32, selected and concatenated from
  the simulator's own keys);
* ``"goal_distance"``: the ground-truth distance to the goal, for evaluation only;
* ``"success"``: ``goal_distance < task.success_distance``.

and makes success examples (``goal_examples``) offline by putting the simulator into goal configurations, checked
against the success predicate. Nothing is downloaded. The tasks here are dm_control tasks through TorchRL's
:class:`~torchrl.envs.DMControlEnv`; they are not in the MURAL paper, so the thresholds are ours (documented per
task and in ``docs/tasks.md``).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import Compose, DoubleToFloat, EnvBase, SerialEnv, StepCounter, Transform, TransformedEnv

__all__ = [
    "GoalTaskTransform",
    "GoalTask",
    "DMCTask",
    "DMCPointMassTask",
    "DMCReacherTask",
    "TASKS",
    "MUJOCO_TASKS",
    "available_tasks",
    "get_task",
    "register_task",
]


class GoalTaskTransform(Transform):
    """Write ``observation``, ``goal_distance`` and ``success`` from a simulator's own keys.

    Args:
        observation_keys (sequence of str): keys concatenated (last dim, float32) into ``"observation"``; they stay
            in the tensordict.
        distance_fn (callable): ``td -> [..., 1]`` ground-truth distance to the goal, from the same tensordict.
        success_distance (float): success when the distance is below this.

    Examples:
        >>> task = DMCPointMassTask()
        >>> env = task.make_env(num_envs=2)
        >>> td = env.rollout(3)
        >>> td["next", "observation"].shape, td["next", "success"].dtype
        (torch.Size([2, 3, 4]), torch.bool)
    """

    def __init__(self, observation_keys: Sequence[str], distance_fn: Callable, success_distance: float) -> None:
        if not observation_keys:
            raise ValueError("observation_keys must name at least one key.")
        if not (isinstance(success_distance, (int, float)) and success_distance > 0):
            raise ValueError(f"success_distance must be > 0, got {success_distance!r}.")
        super().__init__(in_keys=list(observation_keys), out_keys=["observation", "goal_distance", "success"])
        self.distance_fn = distance_fn
        self.success_distance = float(success_distance)

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        parts = [td.get(k).to(torch.float32) for k in self.in_keys]
        td.set("observation", torch.cat([p if p.ndim > td.batch_dims else p.unsqueeze(-1) for p in parts], -1))
        dist = self.distance_fn(td).to(torch.float32).reshape(*td.batch_size, 1)
        td.set("goal_distance", dist)
        td.set("success", dist < self.success_distance)
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._write(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        lead = observation_spec.shape
        dim = 0
        for key in self.in_keys:
            shape = observation_spec[key].shape
            dim += shape[-1] if len(shape) > len(lead) else 1
        device = observation_spec.device
        observation_spec["observation"] = Unbounded(shape=(*lead, dim), dtype=torch.float32, device=device)
        observation_spec["goal_distance"] = Unbounded(shape=(*lead, 1), dtype=torch.float32, device=device)
        observation_spec["success"] = Binary(n=1, shape=(*lead, 1), dtype=torch.bool, device=device)
        return observation_spec


class GoalTask:
    """A goal-reaching task: builds batched envs and generates success examples.

    Subclasses set ``name``, ``observation_keys``, ``success_distance``, ``max_episode_steps`` and implement
    :meth:`_make_base`, :meth:`distance` and :meth:`_goal_observations`.

    The goal-task interface the training script uses, shared with the point mazes
    (:class:`~torchrl_mural.envs.maze_task.PointMazeTask`): :meth:`make_env`, :meth:`goal_examples`,
    :meth:`success_states`, :meth:`goal_state`, :meth:`visit_metrics` (``{}`` here), ``goal_distance_key`` (the env
    output holding the goal distance), ``example_positions`` (``None`` here: no state-space picture) and
    :meth:`snapshot` (``None``: no training picture).
    """

    name: str
    observation_keys: tuple[str, ...]
    success_distance: float
    max_episode_steps: int
    goal_distance_key = "goal_distance"  # written by GoalTaskTransform
    example_positions = None

    def _make_base(self, seed: int) -> EnvBase:
        raise NotImplementedError

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        raise NotImplementedError

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        raise NotImplementedError

    def make_single_env(self, seed: int = 0) -> TransformedEnv:
        """One env: the simulator, float32 outputs, truncation after ``max_episode_steps``, the task keys."""
        base = self._make_base(seed)
        return TransformedEnv(
            base,
            Compose(
                DoubleToFloat(),
                StepCounter(max_steps=self.max_episode_steps),
                GoalTaskTransform(self.observation_keys, self.distance, self.success_distance),
            ),
        )

    def make_env(self, num_envs: int = 1, *, seed: int = 0, device: str | torch.device = "cpu") -> EnvBase:
        """``num_envs`` copies stepping in one process (:class:`~torchrl.envs.SerialEnv`), batch ``[num_envs]``."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}.")
        seeds = [seed + i for i in range(num_envs)]
        env = SerialEnv(num_envs, [lambda s=s: self.make_single_env(s) for s in seeds], device=device)
        env.set_seed(seed)
        return env

    def goal_examples(self, n: int = 150, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` success examples ``[n, d]`` in observation space, each checked against the success predicate."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}.")
        generator = generator if generator is not None else torch.Generator().manual_seed(0)
        obs = self._goal_observations(n, generator).to(torch.float32)
        dist = self.observation_distance(obs)
        if not bool((dist < self.success_distance).all()):
            raise RuntimeError(f"{self.name}: generated goal examples fail the success predicate.")
        return obs

    def success_states(self, n: int = 128, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` states that meet the success predicate, for diagnostics: goal examples (drawn from the success
        region itself)."""
        return self.goal_examples(n, generator=generator)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        """The goal distance ``[...]`` read from observations (for the goal-example check and DDL's goal)."""
        raise NotImplementedError

    def goal_state(self) -> torch.Tensor:
        """One goal observation ``[d]`` (DDL's ``g``): the first goal example of a fixed generator."""
        return self.goal_examples(1, generator=torch.Generator().manual_seed(12345))[0]

    def visit_metrics(self, states: TensorDictBase) -> dict[str, float]:
        """Where a batch of visited states lies, for tasks whose claim is about exploration (the point mazes with
        hidden rewards); a simulator task has none: ``{}``."""
        return {}


class DMCTask(GoalTask):
    """A dm_control suite task through TorchRL's DMControlEnv whose goal distance is the norm of one observed
    vector: ``distance_key`` in the simulator's output, ``distance_slice`` of it in ``"observation"``."""

    domain: str
    task: str
    distance_key: str
    distance_slice: slice

    def _make_base(self, seed: int) -> EnvBase:
        from torchrl.envs import DMControlEnv

        env = DMControlEnv(self.domain, self.task)
        env.set_seed(seed)
        return env

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        return torch.linalg.vector_norm(td.get(self.distance_key).to(torch.float32), dim=-1, keepdim=True)

    def success_states(self, n: int = 128, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` states that meet the success predicate, for diagnostics: goal examples (drawn from the success
        region itself)."""
        return self.goal_examples(n, generator=generator)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(obs[..., self.distance_slice], dim=-1)


class DMCPointMassTask(DMCTask):
    """dm_control ``point_mass``/``easy``: move a 2-D point mass onto the target at the origin.

    Observation: position (2) and velocity (2). Success (ours; dm_control only has a shaped reward): the mass
    centre within 0.02 of the target centre (target radius 0.015, mass radius 0.01). Episodes: 250 steps.
    Goal examples: the mass placed uniformly within 0.015 of the target with velocities ~ N(0, 0.01), i.e.
    simulator states at rest on the target (the observation *is* qpos, qvel, so no simulation is needed).
    """

    name = "dmc_point_mass_easy"
    domain, task = "point_mass", "easy"
    observation_keys = ("position", "velocity")
    distance_key, distance_slice = "position", slice(0, 2)
    success_distance = 0.02
    max_episode_steps = 250

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        radius = 0.015 * torch.rand(n, generator=generator).sqrt()
        angle = 2 * math.pi * torch.rand(n, generator=generator)
        position = torch.stack([radius * angle.cos(), radius * angle.sin()], -1)
        velocity = 0.01 * torch.randn(n, 2, generator=generator)
        return torch.cat([position, velocity], -1)


class DMCReacherTask(DMCTask):
    """dm_control ``reacher``/``easy``: bring the two-link arm's finger onto a target (new target each episode).

    Observation: joint angles (2), finger-to-target vector (2), joint velocities (2). Success (ours): finger within
    0.05 of the target centre (the target's radius in ``easy``). Episodes: 250 steps. Goal examples: simulator
    states with random joint angles whose fingertip lies in the annulus where targets are drawn (0.05-0.20 from
    the base), the target put at the fingertip up to 0.02, the arm at rest (velocities ~ N(0, 0.01)).
    """

    name = "dmc_reacher_easy"
    domain, task = "reacher", "easy"
    observation_keys = ("position", "to_target", "velocity")
    distance_key, distance_slice = "to_target", slice(2, 4)
    success_distance = 0.05
    max_episode_steps = 250

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        from dm_control import suite

        physics = suite.load(self.domain, self.task).physics
        rows = []
        while len(rows) < n:
            # Shoulder anywhere, wrist within its joint range (+-160 degrees).
            q = (torch.rand(2, generator=generator) * 2 - 1) * torch.tensor([math.pi, 2.79])
            with physics.reset_context():
                physics.named.data.qpos["shoulder"] = float(q[0])
                physics.named.data.qpos["wrist"] = float(q[1])
            finger = torch.as_tensor(physics.named.data.geom_xpos["finger", :2].copy(), dtype=torch.float32)
            if not 0.05 <= float(finger.norm()) <= 0.20:
                continue
            offset_r = 0.02 * torch.rand((), generator=generator).sqrt()
            offset_a = 2 * math.pi * torch.rand((), generator=generator)
            to_target = torch.stack([offset_r * offset_a.cos(), offset_r * offset_a.sin()])
            velocity = 0.01 * torch.randn(2, generator=generator)
            rows.append(torch.cat([q, to_target, velocity]))
        return torch.stack(rows)


TASKS: dict[str, type[GoalTask]] = {cls.name: cls for cls in (DMCPointMassTask, DMCReacherTask)}

# The MuJoCo task families of issue 6 (docs/tasks.md), by name -> "module:class": imported on demand, since their
# modules import this one and metaworld / gymnasium-robotics are the optional ``mujoco-tasks`` extra. Kept apart
# from TASKS, whose tests assume the two-key dm_control layout.
MUJOCO_TASKS: dict[str, str] = {
    "sawyer_push": "torchrl_mural.envs.metaworld_tasks:SawyerPushTask",
    "sawyer_door": "torchrl_mural.envs.metaworld_tasks:SawyerDoorTask",
    "sawyer_pick": "torchrl_mural.envs.metaworld_tasks:SawyerPickTask",
    "ant_maze": "torchrl_mural.envs.robotics_tasks:AntMazeTask",
    "hand_relocate": "torchrl_mural.envs.robotics_tasks:HandRelocateTask",
    "dmc_manipulator_bring_ball": "torchrl_mural.envs.dmc_manipulation:DMCManipulatorBringBallTask",
}


def available_tasks() -> list[str]:
    """Every task name ``get_task`` accepts."""
    return sorted({*TASKS, *MUJOCO_TASKS})


def register_task(cls: type[GoalTask]) -> type[GoalTask]:
    """Make the :class:`GoalTask` subclass ``cls`` available as ``get_task(cls.name)`` (and to an env config with
    ``kind: task``, ``task: <cls.name>``; docs/extending.md). Usable as a class decorator.

    Examples:
        >>> from torchrl_mural.envs.tasks import TASKS, DMCPointMassTask, register_task
        >>> @register_task
        ... class FarPointMass(DMCPointMassTask):
        ...     name = "far_point_mass"
        >>> TASKS.pop("far_point_mass") is FarPointMass
        True
    """
    if not (isinstance(cls, type) and issubclass(cls, GoalTask)) or not getattr(cls, "name", None):
        raise TypeError(f"register_task takes a GoalTask subclass with a name, got {cls!r}.")
    if cls.name in TASKS or cls.name in MUJOCO_TASKS:
        raise ValueError(f"A task named {cls.name!r} is registered already.")
    TASKS[cls.name] = cls
    return cls


def get_task(name: str, /, **options: object) -> GoalTask:
    """The task registered as ``name`` (in :data:`TASKS` or :data:`MUJOCO_TASKS`), built with ``options``.

    Args:
        name (str): a registered task name (:func:`available_tasks`).
        **options: keyword arguments of the task's constructor (``env.task_options`` in conf, e.g. the ant's
            ``actuator_gear``); an option the constructor does not take is refused by name.

    Examples:
        >>> get_task("dmc_point_mass_easy").name
        'dmc_point_mass_easy'
        >>> get_task("dmc_point_mass_easy", gear=30)
        Traceback (most recent call last):
        ...
        ValueError: task 'dmc_point_mass_easy' takes no option 'gear' (env.task_options in conf); its options: [].
    """
    if name in TASKS:
        cls = TASKS[name]
    elif name in MUJOCO_TASKS:
        import importlib

        module, attr = MUJOCO_TASKS[name].split(":")
        cls = getattr(importlib.import_module(module), attr)
    else:
        raise ValueError(f"Unknown task {name!r}; available tasks: {available_tasks()}.")
    parameters = inspect.signature(cls).parameters.values()
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        accepted = [p.name for p in parameters if p.kind in named]
        for option in options:
            if option not in accepted:
                raise ValueError(
                    f"task {name!r} takes no option {option!r} (env.task_options in conf); its options: {accepted}."
                )
    return cls(**options)
