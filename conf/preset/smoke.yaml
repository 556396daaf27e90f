# @package _global_
# A few hundred frames through every phase (collection, labelling, classifier training, SAC updates, evaluation,
# pictures, checkpoint): a test, not an experiment. The classifier's own small sizes: conf/preset_classifier/smoke_*.yaml.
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
eval:
  every_epochs: 2
  num_episodes: 1
  picture_resolution: 12
checkpoint:
  every_epochs: 2
