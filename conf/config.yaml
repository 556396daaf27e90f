# MURAL and its baselines on one SAC script: python sota-implementations/mural/mural.py env=<env> baseline=<b> preset=<p>
# Order matters: this file first, then the groups, then the preset (global overrides) and its per-classifier files,
# then the command line.
defaults:
  - _self_
  - env: zigzag_maze
  - classifier: meta_nml
  - baseline: mural
  - logger: csv
  - preset: cpu
  # Values for one preset x classifier (e.g. smoke's tiny meta-NML pools, the paper's Table 4), then for one preset x
  # env x classifier (the paper's per-task values): Hydra's specialised configs, applied only when the file exists.
  - optional preset_classifier: ${preset}_${classifier}
  - optional preset_env_classifier: ${preset}_${env}_${classifier}

seed: 0
device: cpu
num_threads: 1          # torch intra-op threads (null: torch's default). 1: a run on 2 threads is only ~1.14x faster
                        # alone and ~10x slower on small ops next to another job (benchmarks/results/bench_epoch_threads*)
resume: false          # continue the run in hydra.run.dir from its checkpoint
plugins: []            # modules imported before the run is built: one's own reward models, tasks, maze layouts
                       # register themselves there (docs/extending.md)

collector:
  num_envs: 10                 # batched envs; one collector batch = one epoch
  frames_per_batch: 1000       # env steps per epoch (appendix: 1000 samples per epoch)
  total_frames: 150_000
  init_random_frames: auto     # uniform-random initial steps; auto: the task's env.learner value, else 1000 (authors)

replay_buffer:
  size: 500_000

network:
  hidden_sizes: [256, 256]     # policy and Q (the authors' code; the appendix says 512)
  encoding: none               # none | fourier: random Fourier features of the observation for actor and Q
  fourier:                     # torchrl_mural.modules.FourierFeatures (used with encoding=fourier)
    num_features: 32
    sigma: auto                # auto: the task's env.learner.fourier_sigma, else 1.0 (builders.TASK_LEARNER_DEFAULTS)
    dims: null                 # null: every observation dim
    learnable: false
    seed: 0
  critic_layer_norm: false     # LayerNorm after each hidden layer of Q

optim:
  loss: auto                   # auto: lean_sac where it applies, else sac | lean_sac: torchrl_mural.objectives.LeanSACLoss,
                               # SACLoss's numbers to the bit with the Q ensemble as stacked weights, ~25 % cheaper
                               # steps (critics of Linear and ReLU layers behind a fixed encoder: no critic_layer_norm,
                               # no learnable encoding) | sac: TorchRL's SACLoss | crossq: TorchRL's CrossQLoss, no
                               # target networks, a batch-renormalised critic (optim.crossq)
  lean_twin_critics: false     # true: LeanSACLoss's two critics start as copies of one and stay identical, as in its
                               # runs made before the fix (kept so that they replay; docs/experiments/schedule.md)
  batch_size: 256
  utd_ratio: 1.0               # SAC updates per env step
  lr: 3.0e-4
  fused: false                 # true: torch's fused Adam kernel, ~6 % faster steps here, losses differ in the 8th
                               # digit (docs/experiments/epoch-cost.md); false keeps committed runs reproducible
  gamma: 0.99
  tau: 0.005
  alpha_init: 1.0
  target_entropy: auto         # auto = -dim(A) (the authors); a float keeps the policy wider
  crossq:                      # optim.loss=crossq only; CrossQ's values (Bhatt et al., ICLR 2024)
    batch_renorm_momentum: 0.01
    batch_renorm_warmup: 100000  # critic updates of plain batch norm before the renormalisation terms apply
    policy_delay: 3            # critic updates per actor and temperature update
    adam_beta1: 0.5

eval:
  every_epochs: 5
  num_episodes: 3              # deterministic episodes (identical from the fixed start; kept as the authors)
  picture_resolution: 50
  pictures: true

checkpoint:
  every_epochs: 10
  snapshot_epochs: []          # checkpoint epochs never pruned (e.g. [10, 50, 150] for reproduce/cnml_fidelity.py)

hydra:
  run:
    dir: runs/${baseline.name}/${env.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/${baseline.name}_${env.name}_${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
