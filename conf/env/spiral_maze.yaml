name: spiral_maze
kind: point_maze
layout: spiral
shuffled_grid: false
shuffle_seed: 0
hidden_rewards: false
max_episode_steps: 100
goal_example_radius: 0.5           # the examples over the whole success region (docs/deviations.md); null: the
                                   # layout's 0.05 disc around the goal (the authors' generator, preset=paper)
num_goal_examples: 150
classifier_keys: [observation]
