# TabularCNML (torchrl_mural.nml.TabularCNML) on a grid over the observation box: exact CNML from counts
# (Theorem 1), the "idealized NML" of the appendix.
name: tabular
bins: 32
every_epochs: 1
fit_steps: null
initial_fit_steps: null
negatives_per_fit: null        # count every stored state
negatives_cell_size: null      # needs negatives_per_fit; see meta_nml.yaml
negatives_cap_quantile: 0.5
