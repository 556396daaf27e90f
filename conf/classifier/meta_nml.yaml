# MetaNML (torchrl_mural.nml.MetaNML): meta-learned CNML, one SGD step per candidate label at query time.
name: meta_nml
hidden_sizes: [512, 512]
lambda_dist: 0.5
k_query: 1.0
inner_lr: 0.01
outer_lr: 1.0e-3
adapt_steps: 1
adaptation_batch_size: 64
outer_batch_size: 64           # null = the authors' 2047-point outer set (slow on CPU)
adaptation_mode: shared        # shared | per_query | full
first_order: false
num_query_points: 128
num_pool_positives: 1024
num_pool_negatives: 1024
tasks_per_step: 16
queries_from: negatives
# schedule (torchrl_mural.training.ClassifierTrainer)
every_epochs: 1
fit_steps: 16                  # one meta-epoch of 128 points x 2 labels / 16 tasks per step
initial_fit_steps: 160         # the authors run 10 meta-epochs at RL epoch 0
negatives_per_fit: 1024
