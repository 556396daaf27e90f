"""The paper's Sawyer tasks (push, door, pick) on metaworld 3.1.1 envs, with the authors' observations and goals.

Each task is a thin ``gymnasium.Wrapper`` over one metaworld ``SawyerXYZEnv`` (built directly from
``metaworld.env_dict.ALL_V3_ENVIRONMENTS``, no benchmark/task sampling):

* a *fixed* goal and the start distribution of the authors' multiworld envs (``mural-original-notes.md`` §4.2),
  set through metaworld's own reset hook (the frozen ``_last_rand_vec``);
* a dict observation of named components (hand xyz, puck xy, door angle...) read from the simulator;
* the reduced action of the paper mapped to metaworld's 4-D action (mocap xyz deltas + gripper effort);
* no termination; the TorchRL ``StepCounter`` truncates at ``max_episode_steps`` (100, as the authors).

The env's reward is the sparse success indicator (:class:`~torchrl_mural.envs.gym_tasks.SparseSuccessReward`).
Control: metaworld's mocap with ``action_scale`` 0.02 (2 cm per step per axis, the authors' value) and metaworld's
``frame_skip`` 5 (the authors' multiworld model used 50 sub-steps of another timestep).
"""

from __future__ import annotations

import math
import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_mural.envs.gym_tasks import GymTask, require

__all__ = ["SawyerGoalEnv", "SawyerPushTask", "SawyerDoorTask", "SawyerPickTask"]


def _gym():
    return require("gymnasium")


class SawyerGoalEnv:
    """Factory of the fixed-goal gymnasium wrapper around a metaworld env (built lazily: metaworld is optional).

    Args:
        env_name (str): metaworld v3 env name, e.g. ``"push-v3"``.
        task (SawyerTask): the task that defines the reset, the action map and the observation.
        seed (int): seeds the task's start distribution and metaworld's RNG.

    Examples:
        >>> env = SawyerGoalEnv.make("push-v3", SawyerPushTask(), seed=0)
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), env.action_space.shape
        (['hand_pos', 'puck_xy'], (2,))
    """

    @staticmethod
    def make(env_name: str, task: SawyerTask, seed: int):
        gym = _gym()
        require("metaworld")
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        class _Wrapper(gym.Wrapper):
            def __init__(self) -> None:
                env = ALL_V3_ENVIRONMENTS[env_name]()
                # No metaworld Task object: the start state comes from the frozen rand vec set before every reset.
                env._set_task_called = True
                env._freeze_rand_vec = True
                env._partially_observable = True
                env.max_path_length = 2**31  # metaworld raises past it; TorchRL's StepCounter truncates instead
                # metaworld's own shaped reward is never used, and it raises on states its fixed starts do not
                # expect (a negative caging margin once the hand starts below metaworld's default): skip it.
                env.evaluate_state = lambda obs, action: (0.0, {})
                env.action_scale = task.action_scale
                env.hand_init_pos = np.asarray(task.hand_init, dtype=np.float64)
                env.mocap_low = np.asarray(task.mocap_low, dtype=np.float64)
                env.mocap_high = np.asarray(task.mocap_high, dtype=np.float64)
                env.seed(seed)
                super().__init__(env)
                self.rng = np.random.default_rng(seed)
                self.action_space = gym.spaces.Box(-1.0, 1.0, (task.action_dim,), dtype=np.float32)
                self.observation_space = gym.spaces.Dict(
                    {k: gym.spaces.Box(-np.inf, np.inf, (d,), dtype=np.float64) for k, d in task.components.items()}
                )

            def reset(self, *, seed: int | None = None, options: dict | None = None):
                if seed is not None:
                    self.rng = np.random.default_rng(seed)
                    self.env.seed(seed)
                self.env._last_rand_vec = task.rand_vec(self.env, self.rng)
                self.env.reset()
                task.after_reset(self.env, self.rng)
                return task.observe(self.env), {}

            def step(self, action):
                self.env.step(task.full_action(self.env, np.asarray(action, dtype=np.float64)))
                return task.observe(self.env), 0.0, False, False, {}

        return _Wrapper()


class SawyerTask(GymTask):
    """A metaworld Sawyer task: subclasses set the metaworld env, the components, the start and the action map."""

    env_name: str
    components: dict[str, int]
    action_dim: int
    max_episode_steps = 100
    action_scale = 0.02
    hand_init: tuple[float, float, float]
    mocap_low: tuple[float, float, float]
    mocap_high: tuple[float, float, float]
    gripper: float = 1.0  # fixed gripper effort (closed) where the action leaves it out

    def _make_gym_env(self, seed: int):
        return SawyerGoalEnv.make(self.env_name, self, seed)

    # -- hooks used by the wrapper (numpy, on the metaworld env) --
    def rand_vec(self, env, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def after_reset(self, env, rng: np.random.Generator) -> None:
        pass

    def observe(self, env) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def full_action(self, env, action: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @staticmethod
    def _set_goal_site(env, goal: np.ndarray) -> None:
        # metaworld's reset re-draws its goal >= 0.15 away from the object; the fixed goal replaces it afterwards
        # (the goal only moves the invisible goal site: metaworld's reward is not used).
        env._target_pos = np.asarray(goal, dtype=np.float64).copy()
        env.model.site("goal").pos = env._target_pos

    def _servo_z(self, env, z: float, gain: float = 0.5) -> float:
        """Proportional controller on the hand height: the z action that moves ``gain`` of the error per step."""
        return float(np.clip(gain * (z - env.get_endeff_pos()[2]) / env.action_scale, -1.0, 1.0))


class SawyerPushTask(SawyerTask):
    """Sawyer 2-D pusher (the paper's ``PushForwardEnv``) on metaworld ``push-v3``.

    Observation (5): hand xyz, puck xy. Action (2): hand x, y velocity; the hand height is servoed to 0.05 by a
    proportional controller (as the authors' env holds it) and the gripper is closed. Start: hand at (0, 0.4, 0.07),
    puck at (U(-0.1, 0.1), 0.6). Goal (fixed): puck at (0, 0.75). Success (appendix): puck L2 to the goal < 0.05.
    Episodes: 100 steps. Goal examples (the authors' generator): hand teleported to (0, 0.6, 0.05) and the puck to the
    goal, each with U(-0.01, 0.01) noise on xy (around the fixed goal, without the authors' random-walk bug), then one
    zero-action step; the observation after it.

    Deviations: metaworld's Sawyer model, table and puck instead of multiworld's; hand box (+-0.28, 0.40-0.9,
    0.05-0.3) (metaworld's arm starts its workspace at y = 0.40, the authors' at 0.30).

    Examples:
        >>> task = SawyerPushTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 5])
    """

    name = "sawyer_push"
    env_name = "push-v3"
    components = {"hand_pos": 3, "puck_xy": 2}
    observation_keys = ("hand_pos", "puck_xy")
    action_dim = 2
    success_distance = 0.05
    hand_init = (0.0, 0.4, 0.07)
    mocap_low, mocap_high = (-0.28, 0.40, 0.05), (0.28, 0.9, 0.3)
    hand_z = 0.05
    goal = (0.0, 0.75)
    hand_goal = (0.0, 0.6)

    def rand_vec(self, env, rng):
        puck = np.array([rng.uniform(-0.1, 0.1), 0.6, 0.02])
        return np.concatenate([puck, [0.0, 0.9, 0.02]])  # a placeholder goal far enough for metaworld's check

    def after_reset(self, env, rng):
        self._set_goal_site(env, np.array([*self.goal, 0.02]))

    def observe(self, env):
        return {"hand_pos": env.get_endeff_pos().copy(), "puck_xy": env._get_pos_objects()[:2].copy()}

    def full_action(self, env, action):
        return np.array([action[0], action[1], self._servo_z(env, self.hand_z), self.gripper])

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        goal = torch.tensor(self.goal, dtype=torch.float32)
        return torch.linalg.vector_norm(td.get("puck_xy").to(torch.float32) - goal, dim=-1, keepdim=True)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(obs[..., 3:5] - torch.tensor(self.goal, dtype=obs.dtype), dim=-1)

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        env = self._make_gym_env(int(torch.randint(2**31 - 1, (), generator=generator)))
        env.reset()
        mw = env.unwrapped
        mocap = mw.model.body_mocapid[mw.data.body("mocap").id]
        rows = []
        while len(rows) < n:
            noise = (torch.rand(4, generator=generator).numpy() * 2 - 1) * 0.01
            hand = np.array([self.hand_goal[0] + noise[0], self.hand_goal[1] + noise[1], self.hand_z])
            puck = np.array([self.goal[0] + noise[2], self.goal[1] + noise[3], 0.02])
            for _ in range(10):  # teleport the hand: the mocap there, the weld pulls the arm in a few frames
                mw.data.mocap_pos[mocap] = hand
                mw.do_simulation([1.0, -1.0], mw.frame_skip)
            mw._set_obj_xyz(puck)
            obs, *_ = env.step(np.zeros(2))
            if (
                np.linalg.norm(obs["hand_pos"] - hand) < 0.05
                and np.linalg.norm(obs["puck_xy"] - obs["hand_pos"][:2]) > 0.03
            ):
                rows.append(np.concatenate([obs["hand_pos"], obs["puck_xy"]]))
        return torch.as_tensor(np.stack(rows), dtype=torch.float32)


class SawyerDoorTask(SawyerTask):
    """Sawyer door opening (the paper's ``DoorPullHookEnv``) on metaworld ``door-open-v3``.

    Observation (4): hand xyz, door angle (rad, 0 closed, opening positive). Action (3): hand x, y, z velocity; the
    gripper is closed. Start: metaworld's hand start (0, 0.6, 0.2), door at angle U(0, 0.3) with probability 0.5,
    else 0 (the authors' start). Goal (fixed): angle 0.80 rad (the authors' value; "45 degrees" in the appendix).
    Success (appendix): |angle - 0.80| < 0.035. Episodes: 100 steps. Goal examples: the door joint set in the
    simulator to U(0.77, 0.83) rad, the hand put at the handle's position at that angle (forward kinematics) plus
    U(-0.01, 0.01) noise per axis: where the authors' scripted pull ends, without running the script.

    Deviations: metaworld's door is opened by pulling a handle with the gripper, not by a hook mounted on the arm;
    metaworld's door stands at (0.1, 0.95, 0.15) and opens towards the robot; metaworld's hand box.

    Examples:
        >>> task = SawyerDoorTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 4])
    """

    name = "sawyer_door"
    env_name = "door-open-v3"
    components = {"hand_pos": 3, "door_angle": 1}
    observation_keys = ("hand_pos", "door_angle")
    action_dim = 3
    success_distance = 0.035
    hand_init = (0.0, 0.6, 0.2)
    mocap_low, mocap_high = (-0.5, 0.40, 0.05), (0.5, 1.0, 0.5)
    door_pos = (0.1, 0.95, 0.15)
    goal_angle = 0.80

    def rand_vec(self, env, rng):
        return np.array(self.door_pos)

    def after_reset(self, env, rng):
        angle = rng.uniform(0.0, 0.3) if rng.random() < 0.5 else 0.0
        env._set_obj_xyz(np.array(-angle))  # the hinge opens towards negative qpos

    @staticmethod
    def _angle(env) -> float:
        return -float(env.data.joint("doorjoint").qpos[0])

    def observe(self, env):
        return {"hand_pos": env.get_endeff_pos().copy(), "door_angle": np.array([self._angle(env)])}

    def full_action(self, env, action):
        return np.array([action[0], action[1], action[2], self.gripper])

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        return (td.get("door_angle").to(torch.float32) - self.goal_angle).abs()

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs[..., 3] - self.goal_angle).abs()

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        import mujoco

        env = self._make_gym_env(0)
        env.reset()
        mw = env.unwrapped
        rows = []
        for _ in range(n):
            angle = self.goal_angle + (float(torch.rand((), generator=generator)) * 2 - 1) * 0.03
            mw._set_obj_xyz(np.array(-angle))
            mujoco.mj_forward(mw.model, mw.data)
            handle = mw.data.geom("handle").xpos.copy()
            noise = (torch.rand(3, generator=generator).numpy() * 2 - 1) * 0.01
            rows.append(np.concatenate([handle + noise, [self._angle(mw)]]))
        return torch.as_tensor(np.stack(rows), dtype=torch.float32)


class SawyerPickTask(SawyerTask):
    """Sawyer 3-D pick and place (the paper's ``PickAndPlace3DEnv``) on metaworld ``pick-place-v3``.

    Observation (7): hand xyz, object xyz, gripper opening (metaworld's finger distance normalised to [0, 1]). Action
    (4): hand x, y, z velocity and gripper effort. Start: hand at (0, 0.6, 0.2), object xy ~ U((-0.05, 0.55),
    (0.05, 0.65)) on the table (the authors' box). Goal (fixed): object at (0, 0.6, 0.2), high above the table
    (0.18 above its start height). Success (appendix): object L2 to the goal < 0.06. Episodes: 100 steps. Goal
    examples: a scripted grasp as the authors' (metaworld's ``SawyerPickPlaceV3Policy`` steering to the fixed goal)
    from a few random starts; once the object is held at the goal, the hand jitters with small random xyz actions,
    gripper closed, and every state within the success radius is kept.

    Deviations: metaworld's object is a small cylinder ("puck"), not a ball; the gripper observation is metaworld's
    normalised finger distance (the authors' was the finger qpos in [0, 0.04]) and comes last, not first; hand box
    (+-0.15, 0.45-0.75, 0.05-0.30).

    Examples:
        >>> task = SawyerPickTask()
        >>> task.goal_examples(4).shape
        torch.Size([4, 7])
    """

    name = "sawyer_pick"
    env_name = "pick-place-v3"
    components = {"hand_pos": 3, "obj_pos": 3, "gripper": 1}
    observation_keys = ("hand_pos", "obj_pos", "gripper")
    action_dim = 4
    success_distance = 0.06
    hand_init = (0.0, 0.6, 0.2)
    mocap_low, mocap_high = (-0.15, 0.45, 0.05), (0.15, 0.75, 0.30)
    goal = (0.0, 0.6, 0.2)

    def rand_vec(self, env, rng):
        obj = np.array([rng.uniform(-0.05, 0.05), rng.uniform(0.55, 0.65), 0.02])
        return np.concatenate([obj, [0.0, 0.9, 0.2]])  # a placeholder goal far enough for metaworld's check

    def after_reset(self, env, rng):
        self._set_goal_site(env, np.array(self.goal))

    def observe(self, env):
        gripper = env._get_curr_obs_combined_no_goal()[3:4].copy()
        return {
            "hand_pos": env.get_endeff_pos().copy(),
            "obj_pos": env._get_pos_objects()[:3].copy(),
            "gripper": gripper,
        }

    def full_action(self, env, action):
        return action

    def distance(self, td: TensorDictBase) -> torch.Tensor:
        goal = torch.tensor(self.goal, dtype=torch.float32)
        return torch.linalg.vector_norm(td.get("obj_pos").to(torch.float32) - goal, dim=-1, keepdim=True)

    def observation_distance(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(obs[..., 3:6] - torch.tensor(self.goal, dtype=obs.dtype), dim=-1)

    def _goal_observations(self, n: int, generator: torch.Generator) -> torch.Tensor:
        import warnings

        from metaworld.policies import SawyerPickPlaceV3Policy

        policy = SawyerPickPlaceV3Policy()
        rows: list[np.ndarray] = []
        attempts = 0
        while len(rows) < n:
            attempts += 1
            if attempts > 20:
                raise RuntimeError(f"{self.name}: the scripted grasp failed to reach the goal in 20 attempts.")
            env = self._make_gym_env(int(torch.randint(2**31 - 1, (), generator=generator)))
            env.reset()
            mw = env.unwrapped
            held = 0
            for _ in range(200):
                full = mw._get_obs()
                full[-3:] = self.goal  # the policy steers to the goal it reads at the end of the observation
                with warnings.catch_warnings():  # metaworld warns that its gains saturate; we clip anyway
                    warnings.simplefilter("ignore", UserWarning)
                    a = np.clip(policy.get_action(full), -1, 1)
                obs, *_ = env.step(a)
                if np.linalg.norm(obs["obj_pos"] - np.array(self.goal)) < 0.03:
                    break
            else:
                continue
            for _ in range(60):  # jitter around the goal, gripper closed; keep the states within the success radius
                jitter = (torch.rand(3, generator=generator).numpy() * 2 - 1) * 0.5
                to_goal = np.clip((np.array(self.goal) - obs["obj_pos"]) * 10.0, -1, 1)
                obs, *_ = env.step(np.concatenate([0.5 * to_goal + jitter, [1.0]]))
                if np.linalg.norm(obs["obj_pos"] - np.array(self.goal)) < 0.05:
                    rows.append(np.concatenate([obs["hand_pos"], obs["obj_pos"], obs["gripper"]]))
                    held += 1
                if len(rows) >= n or held >= math.ceil(n / 3):  # at least three starts for some variety
                    break
        return torch.as_tensor(np.stack(rows[:n]), dtype=torch.float32)
