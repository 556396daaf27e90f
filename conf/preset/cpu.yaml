# @package _global_
# Sized for a 2-core laptop CPU: (512, 512) meta-NML instead of the paper's (2048, 2048); SAC (128, 128) with
# batch 256, one update per env step and 32 random Fourier features (sigma 1) of the observation in front of actor
# and critic -- the learner that passed the oracle gate (docs/experiments/learner-gate.md: 3/3 zigzag seeds at
# >= 80 % eval success by 10k-16k env steps on the oracle reward, 0/3 with raw inputs at 30k). The same learner for
# every method. 10 envs stepping as one batch; 300 epochs of 1000 env steps: MURAL with the classifier group's
# defaults (kernel adaptation draw, grid-cached reward, examples over the success region) first reached the zigzag
# goal at 155k-195k env steps and held it to 300k (docs/experiments/headline.md).
collector:
  num_envs: 10
  frames_per_batch: 1000
  total_frames: 300_000
  init_random_frames: auto   # 1000 (the authors'); a task's env file may choose its own (env.learner)
network:
  hidden_sizes: [128, 128]
  encoding: fourier
  fourier:
    num_features: 32
    sigma: auto        # 1.0 on the mazes; a task's env file may choose its own (env.learner)
optim:
  batch_size: 256
  utd_ratio: 1.0
