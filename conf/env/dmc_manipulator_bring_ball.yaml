# dm_control manipulator/bring_ball through TorchRL (torchrl_mural.envs.dmc_manipulation); not in the MURAL paper,
# the threshold is ours (docs/tasks.md). Success examples are made offline from goal states of the simulator.
name: dmc_manipulator_bring_ball
kind: task
task: dmc_manipulator_bring_ball
max_episode_steps: 250
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
