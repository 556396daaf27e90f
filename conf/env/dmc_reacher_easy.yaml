# dm_control task through TorchRL's DMControlEnv (torchrl_mural.envs.tasks); not in the MURAL paper, thresholds are
# ours (docs/tasks.md). Success examples are made offline from goal configurations of the simulator.
name: dmc_reacher_easy
kind: task
task: dmc_reacher_easy
max_episode_steps: 250
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
