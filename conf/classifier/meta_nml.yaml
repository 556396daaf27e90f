# MetaNML (torchrl_mural.nml.MetaNML): meta-learned CNML, one SGD step per candidate label at query time.
name: meta_nml
hidden_sizes: [512, 512]
lambda_dist: 0.5
k_query: 1.0
inner_lr: 0.1                  # the authors 0.01 (preset=paper): ordering kept, weak bonus
outer_lr: 1.0e-3
adapt_steps: 1
adaptation_batch_size: 64
outer_batch_size: 64           # null = the authors' 2047-point outer set (slow on CPU)
adaptation_mode: auto          # shared | per_query | full | kernel: each query's adaptation points drawn in proportion
                               # to the kernel (better CNML fidelity, labels ~6x dearer; docs/deviations.md) | auto:
                               # kernel where the reward is grid-cached (baseline.reward_cache), shared elsewhere
query_draw: fixed              # MetaNML's default: adaptation sets a function of the state, drawn once per fit |
                               # resample: a fresh draw per call (the authors; the headline runs before issue 34's
                               # re-run, docs/experiments/headline.md)
first_order: false
num_query_points: 128
num_pool_positives: 1024
num_pool_negatives: 4096       # the authors 1024 (preset=paper): a denser context, lower p on visited states
tasks_per_step: 16
queries_from: both             # the authors' mazes: negatives (preset=paper); see docs/deviations.md
encoding: fourier              # none (the paper, preset=paper) | fourier: fixed Fourier features of x before the MLP
fourier:                       # torchrl_mural.modules.FourierFeatures (with encoding=fourier; kernel stays on raw x)
  num_features: 32
  sigma: 1.0
  seed: 0
# schedule (torchrl_mural.training.ClassifierTrainer)
every_epochs: 1
fit_steps: 16                  # one meta-epoch of 128 points x 2 labels / 16 tasks per step
initial_fit_steps: 160         # the authors run 10 meta-epochs at RL epoch 0
negatives_per_fit: 4096        # visited states drawn per fit (the pool above); the authors 1024
negatives_cell_size: null      # null: uniform over the stored states (the paper) | a side, e.g. 0.25: cells drawn by
                               # visit count capped at a quantile, so the goal keeps its reward while the agent stays
negatives_cap_quantile: 0.5    # with negatives_cell_size: the cap (0: every visited cell alike; 1: uniform draw)
