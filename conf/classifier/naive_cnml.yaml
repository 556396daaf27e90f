# NaiveCNML (torchrl_mural.nml.NaiveCNML): CNML by brute force, a small MLP trained per query and label.
# The slow reference: usable in RL only with tiny networks and small datasets (smoke runs, toy problems).
name: naive_cnml
hidden_sizes: [32, 32]
steps_per_query: 50            # training steps per query and label
lr: 1.0e-2
optimizer: adam
every_epochs: 1
fit_steps: null
initial_fit_steps: null
negatives_per_fit: 256
negatives_cell_size: null      # null: uniform over the stored states (the paper) | a side, e.g. 0.25: cells drawn by
                               # visit count capped at a quantile, so the goal keeps its reward while the agent stays
negatives_cap_quantile: 0.5    # with negatives_cell_size: the cap (0: every visited cell alike; 1: uniform draw)
