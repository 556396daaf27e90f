# @package _global_
# The appendix hyper-parameters (Table 3; Tables 4-10 for the chosen classifier and env in
# conf/preset_classifier/paper_<classifier>.yaml and conf/preset_env_classifier/paper_<env>_<classifier>.yaml): 1M env steps in
# epochs of 1000, SAC (512, 512) with batch 1024 and a 500k buffer, meta-NML (2048, 2048). Meant for a GPU.
collector:
  num_envs: 1
  frames_per_batch: 1000
  total_frames: 1_000_000
  init_random_frames: auto   # the authors' 1000 wherever the task's env file chooses none (env.learner)
replay_buffer:
  size: 500_000
env:
  goal_example_radius: null   # the authors' examples: a 0.05 disc around the goal (the layout's own)
baseline:
  reward_cache: null          # exact per-state rewards (so meta-NML's adaptation_mode=auto is the shared draw)
network:
  hidden_sizes: [512, 512]
optim:
  batch_size: 1024
  utd_ratio: 1.0
num_threads: null      # torch's default: the paper's (2048, 2048) / (512, 512) networks use every core
eval:
  every_epochs: 1
