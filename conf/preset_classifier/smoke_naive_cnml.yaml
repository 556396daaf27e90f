# @package classifier
# preset=smoke with this classifier: sizes and schedules small enough for a seconds-long run. Naive CNML trains a
# network per query and label, for every node of the reward grid after each fit (4225 on a maze): 5 steps instead
# of 50 keep a smoke run near a minute.
hidden_sizes: [32, 32]
fit_steps: 2
initial_fit_steps: 2
negatives_per_fit: 256
steps_per_query: 5
