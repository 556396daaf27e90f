# @package classifier
# preset=paper, VICE on the door task: the appendix's bold n_VICE.
fit_steps: 5
