# @package classifier
# preset=smoke with this classifier: sizes and schedules small enough for a seconds-long run.
fit_steps: 2
initial_fit_steps: 2
negatives_per_fit: 256
