# @package classifier
# preset=smoke with this classifier: sizes and schedules small enough for a seconds-long run.
hidden_sizes: [32, 32]
