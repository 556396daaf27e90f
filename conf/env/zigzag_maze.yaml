name: zigzag_maze
kind: point_maze
layout: zigzag
shuffled_grid: false
shuffle_seed: 0
hidden_rewards: false
max_episode_steps: 100
num_goal_examples: 150
classifier_keys: [observation]
# Appendix Table 4 (bold values) and the authors' variants (mural-original-notes §1.9), used by preset=paper.
paper:
  meta_nml_hidden_sizes: [2048, 2048]
  lambda_dist: 0.5
  k_query: 1.0
  num_query_points: 128
  queries_from: negatives
  n_vice: 2
  vice_mixup_alpha: 1.0
  vice_weight_decay: 5.0e-3
