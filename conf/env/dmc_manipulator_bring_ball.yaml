# dm_control manipulator/bring_ball through TorchRL (torchrl_mural.envs.dmc_manipulation); not in the MURAL paper,
# the threshold is ours (docs/tasks.md). Success examples are made offline from goal states of the simulator.
name: dmc_manipulator_bring_ball
kind: task
task: dmc_manipulator_bring_ball
max_episode_steps: 250
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
paper:                          # no appendix values: the zigzag-maze ones, for preset=paper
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
    outer_batch_size: null
  mle:
    fit_steps: 2
    mixup_alpha: 1.0
    weight_decay: 5.0e-3
  dynamical_distance:
    steps_per_train: 4
    train_every: 16
