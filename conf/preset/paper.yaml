# @package _global_
# The appendix hyper-parameters (Table 3, and Tables 4-10 for the chosen env via env.paper): 1M env steps in
# epochs of 1000, SAC (512, 512) with batch 1024 and a 500k buffer, meta-NML (2048, 2048). Meant for a GPU.
collector:
  num_envs: 1
  frames_per_batch: 1000
  total_frames: 1_000_000
  init_random_frames: 1000
replay_buffer:
  size: 500_000
network:
  hidden_sizes: [512, 512]
optim:
  batch_size: 1024
  utd_ratio: 1.0
classifier:
  hidden_sizes: ${env.paper.meta_nml_hidden_sizes}
  lambda_dist: ${env.paper.lambda_dist}
  k_query: ${env.paper.k_query}
  num_query_points: ${env.paper.num_query_points}
  queries_from: ${env.paper.queries_from}
  outer_batch_size: null
eval:
  every_epochs: 1
