# @package classifier
# preset=paper with meta-NML: appendix Table 4 (bold values) and the authors' variants (mural-original-notes §1.9), the
# same on every task (the release has no per-task meta-NML values).
hidden_sizes: [2048, 2048]
lambda_dist: 0.5
k_query: 1.0
num_query_points: 128
queries_from: negatives
inner_lr: 0.01                # the authors' inner step (our default 0.1: docs/deviations.md)
encoding: none                # the paper: raw inputs
num_pool_negatives: 1024
negatives_per_fit: 1024
outer_batch_size: null        # the authors' 2047-point outer set
query_draw: resample          # the authors: the query point plus 63 points drawn afresh at every reward call
