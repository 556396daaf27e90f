# @package _global_
# Sized for a 2-core laptop CPU: (512, 512) meta-NML instead of the paper's (2048, 2048), SAC (256, 256) with
# batch 256 (the authors' code), 10 envs stepping as one batch. About 150 epochs of 1000 env steps.
collector:
  num_envs: 10
  frames_per_batch: 1000
  total_frames: 150_000
  init_random_frames: 1000
network:
  hidden_sizes: [256, 256]
optim:
  batch_size: 256
  utd_ratio: 0.5
