# Dexterous hand relocation on gymnasium-robotics Adroit (torchrl_mural.envs.robotics_tasks; docs/tasks.md): the
# policy sees the full state, the classifier the object position only (the paper's privileged classifier input).
name: hand_relocate
kind: task
task: hand_relocate
max_episode_steps: 200
num_goal_examples: 150
classifier_keys: [object_pos]
distance_key: goal_distance
