# MLEClassifier (torchrl_mural.nml.MLEClassifier): the VICE success classifier.
name: mle
hidden_sizes: [256, 256]
lr: 1.0e-4
weight_decay: 5.0e-3
mixup_alpha: 1.0
batch_size: 128
every_epochs: 1
fit_steps: 2                   # n_VICE
initial_fit_steps: 1
negatives_per_fit: 4096
