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
# Appendix Table 5 (bold values) and the authors' variants (mural-original-notes §1.9), merged into the classifier group by preset=paper.
paper:
  meta_nml:
    hidden_sizes: [2048, 2048]
    lambda_dist: 0.5
    k_query: 1.0
    num_query_points: 128
    queries_from: negatives
    inner_lr: 0.01                # the authors' inner step (our default 0.1: docs/deviations.md)
    encoding: none                # the paper: raw inputs
    num_pool_negatives: 1024
    negatives_per_fit: 1024
    outer_batch_size: null        # the authors' 2047-point outer set
  mle:                            # VICE (and the VICE part of vice_count / vice_rnd)
    fit_steps: 2                  # n_VICE
    mixup_alpha: 1.0
    weight_decay: 5.0e-3
  dynamical_distance:             # DDL: N_d and the training frequency
    steps_per_train: 2
    train_every: 64
