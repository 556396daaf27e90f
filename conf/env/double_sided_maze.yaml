name: double_sided_maze
kind: point_maze
layout: double_sided
shuffled_grid: false
shuffle_seed: 0
hidden_rewards: true   # the env pays the hidden sparse rewards (appendix A.5.2)...
add_env_reward: true   # ...and they reach the agent on top of the learned reward (the authors' kwargs lost them)
max_episode_steps: 100
goal_example_radius: null          # this layout draws its examples from a box (a radius is refused)
num_goal_examples: 150
classifier_keys: [observation]
