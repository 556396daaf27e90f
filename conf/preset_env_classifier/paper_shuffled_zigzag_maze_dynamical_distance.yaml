# @package classifier
# preset=paper, DDL on a point maze: appendix Table 4.
steps_per_train: 2
train_every: 64
