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
negatives_cell_size: null      # null: uniform over the stored states (the paper) | a side, e.g. 0.25: cells drawn by
                               # visit count capped at a quantile, so the goal keeps its reward while the agent stays
negatives_cap_quantile: 0.5    # with negatives_cell_size: the cap (0: every visited cell alike; 1: uniform draw)
