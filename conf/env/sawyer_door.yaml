# The paper's Sawyer task on metaworld 3.1.1 (torchrl_mural.envs.metaworld_tasks; docs/tasks.md): fixed goal, the
# authors' observation, start and appendix success threshold. Success examples are made offline from goal states.
name: sawyer_door
kind: task
task: sawyer_door
max_episode_steps: 100
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
# The learner the oracle gate chose (docs/tasks.md: passes at 265k env steps, seed 0): Fourier features at 8x the
# maze scale for coordinates of ~0.05-0.9 m and angles of ~1 rad, the oracle's reward x100 to match the mazes'
# magnitude, and 20k uniform-random initial steps so that the gripper finds the handle before the policy narrows.
learner:
  fourier_sigma: 8.0
  oracle_reward_scale: 25
  init_random_frames: 20000
