# DynamicalDistance (torchrl_mural.objectives.DynamicalDistance): DDL's d(s, s') regressed on time gaps of
# same-trajectory pairs (torchrl_mural.training.DistanceTrainer). The "classifier" slot holds the reward model.
name: dynamical_distance
hidden_sizes: [256, 256]
lr: 3.0e-4
batch_size: 256
train_every: 64          # env steps between trainings (appendix "training frequency", bold 64 on the mazes)
steps_per_train: 2       # N_d
