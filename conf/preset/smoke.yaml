# @package _global_
# A few hundred frames through every phase (collection, labelling, classifier training, SAC updates, evaluation,
# pictures, checkpoint): a test, not an experiment.
collector:
  num_envs: 2
  frames_per_batch: 200
  total_frames: 600
  init_random_frames: 200
replay_buffer:
  size: 10_000
network:
  hidden_sizes: [32, 32]
optim:
  batch_size: 32
  utd_ratio: 0.05
classifier_by_name:             # merged into the chosen classifier only (the others do not take these keys)
  meta_nml: {hidden_sizes: [32, 32], fit_steps: 2, initial_fit_steps: 2, negatives_per_fit: 256,
             num_query_points: 8, num_pool_positives: 64, num_pool_negatives: 64, tasks_per_step: 4}
  mle: {hidden_sizes: [32, 32], fit_steps: 2, initial_fit_steps: 2, negatives_per_fit: 256}
  naive_cnml: {hidden_sizes: [32, 32], fit_steps: 2, initial_fit_steps: 2, negatives_per_fit: 256}
  tabular: {fit_steps: 2, initial_fit_steps: 2, negatives_per_fit: 256}
  dynamical_distance: {hidden_sizes: [32, 32]}
eval:
  every_epochs: 2
  num_episodes: 1
  picture_resolution: 12
checkpoint:
  every_epochs: 2
