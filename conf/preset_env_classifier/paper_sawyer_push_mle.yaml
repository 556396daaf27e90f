# @package classifier
# preset=paper, VICE on the push task: the appendix's bold n_VICE.
fit_steps: 10
