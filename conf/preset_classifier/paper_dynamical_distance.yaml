# @package classifier
# preset=paper with DDL: N_d and the training frequency of the MuJoCo tasks; the point mazes' own values (Table 4)
# are in preset_env_classifier/paper_<maze>_dynamical_distance.yaml.
steps_per_train: 4
train_every: 16
