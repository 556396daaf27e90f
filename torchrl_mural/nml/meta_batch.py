"""Meta-batches for meta-NML: (query, proposed label) tasks with kernel-weighted adaptation and outer sets."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Literal

import torch
from tensordict import TensorDict

from torchrl_mural.nml.base import check_int, check_labelled_sets, check_positive
from torchrl_mural.nml.kernels import draw_by_kernel, kernel_weights, query_importance_weight

__all__ = ["MetaBatchSampler"]


class MetaBatchSampler:
    """Builds meta-NML meta-batches from a positive pool (success examples) and a negative pool (visited states).

    As in the authors' code (``vice.py::_epoch_after_hook``, ``nml.py``), at construction it draws, with replacement:

    * a **query pool** of ``num_query_points`` states (replay states, i.e. ``negatives``; ``queries_from="both"``
      takes half from each set, as the Ant variant does);
    * a balanced **meta-test pool** ("the pool") of ``num_pool_positives + num_pool_negatives`` labelled points
      (1024 goal examples + 1024 replay states), unless ``balance=False``, which uses the two sets as they are.

    Every query point becomes TWO tasks, one per proposed label y ∈ {0, 1}. (The authors' task indexing,
    ``i mod (num_tasks/2)`` with label ``i mod 2``, had a parity bug that gave each point one label twice; we pair
    every point with both labels, as the appendix describes.) For each task:

    * **adaptation set** (inner loss): the query ``(x_q, y)`` at index 0 plus ``adaptation_batch_size − 1`` pool points
      drawn without replacement, weighted by the kernel ``K(x, x_q)`` (eq. 13). The query's weight is the
      importance weight ``query_importance_weight(N, adaptation_batch_size, k_query)`` (= k_query/32 for N=2048,
      b=64; the authors use ⌈N/b⌉ with b, not b−1, and so do we). With ``adaptation_sampling="kernel"`` the
      ``b − 1`` points are instead drawn with replacement with probability ``∝ K(x_i, x_q)`` over the whole pool,
      each carrying weight ``Σ_i K(x_i, x_q) / (b − 1)``, and the query weight is ``k_query``: an unbiased estimate
      of the full-pool step (every pool point at its kernel weight, as ``MetaNML(adaptation_mode="full")``) whose
      normaliser ``Σ w`` is exact. Not the authors' estimator (see :class:`~torchrl_mural.nml.MetaNML`,
      ``adaptation_mode="kernel"``).
    * **outer set** (meta loss under the adapted parameters): the query with its proposed label at index 0, plus
      ``outer_batch_size`` pool points, kernel-weighted:

      - ``outer_sampling="uniform"``: drawn uniformly without replacement, query weight
        ``query_importance_weight(N, outer_batch_size, k_query)``. ``outer_batch_size=None`` means the authors'
        ``B − 1 = N − 1`` points (query weight k_query/2), at ~13x the cost of 64 points on CPU.
        (The authors stratify 1023 positives + 1023 negatives; with a 50/50 pool this agrees in expectation.)
      - ``outer_sampling="kernel"`` (default): an unbiased, cheaper estimate of the authors' full outer loss. The
        points are drawn with replacement with probability ``∝ K(x_i, x_q)`` over the whole pool, each carrying
        weight ``Σ_i K(x_i, x_q) / outer_batch_size``, so the weighted sum is an unbiased estimate of
        ``Σ_i K_i CE_i`` and the normaliser ``Σ w`` is exact; the query keeps the full-pool weight
        ``query_importance_weight(N, N − 1, k_query)`` (k_query/2). With clustered data most of the 2047 kernel
        weights are negligible, so uniform subsampling wastes points; the kernel draw spends them where the
        weight is. Measured by ``benchmarks/bench_meta_nml.py`` on clustered early-RL-like data, (256, 256),
        same tasks and adaptation sets, against the authors' 2047 uniform points (relative error of the meta-batch
        loss / meta-gradient, two runs with 16 and 64 tasks): 64 kernel-sampled points 0.2-2.5 % / 1.6-12 %
        (256 points: 0.2-1.5 % / 0.4-7 %), where 64 uniform points are off by 100-120 % / 210-250 %. A
        meta-training epoch at (2048, 2048) costs ~5.5 s instead of ~120 s on 2 quiet CPU cores.

    The tasks come out as a :class:`~tensordict.TensorDict` of batch shape ``[P, 2]`` (points, labels) with the default
    keys of :class:`~torchrl_mural.objectives.MetaNMLLoss`.

    Args:
        positives (Tensor): ``[N+, d]`` success examples (label 1).
        negatives (Tensor): ``[N-, d]`` visited states (label 0).

    Keyword Args:
        lambda_dist (float, optional): kernel width (weight 0.1 at this distance). Defaults to ``0.5``.
        k_query (float, optional): multiplier of the query weight. Defaults to ``1.0``.
        num_query_points (int, optional): size of the query pool. Defaults to ``128``.
        num_pool_positives (int, optional): goal examples in the pool. Defaults to ``1024``.
        num_pool_negatives (int, optional): visited states in the pool. Defaults to ``1024``.
        adaptation_batch_size (int, optional): points per adaptation set, the query included. Defaults to ``64``.
        outer_batch_size (int, optional): pool points per outer set (plus the query); ``None`` = the authors'
            ``N − 1``. Defaults to ``64``.
        outer_sampling (str, optional): ``"kernel"`` or ``"uniform"``. Defaults to ``"kernel"``.
        adaptation_sampling (str, optional): ``"uniform"`` (the authors) or ``"kernel"``. Defaults to ``"uniform"``.
        queries_from (str, optional): ``"negatives"`` or ``"both"``. Defaults to ``"negatives"``.
        balance (bool, optional): draw the balanced pool; ``False`` uses the sets as given. Defaults to ``True``.

    Examples:
        >>> sampler = MetaBatchSampler(torch.randn(20, 2) + 2, torch.randn(50, 2), num_query_points=8,
        ...                            num_pool_positives=32, num_pool_negatives=32, adaptation_batch_size=16,
        ...                            outer_batch_size=16)
        >>> td = sampler.sample_tasks(sampler.query_pool[:4])
        >>> td.batch_size, td["adaptation_input"].shape, td["outer_input"].shape
        (torch.Size([4, 2]), torch.Size([4, 2, 16, 2]), torch.Size([4, 2, 17, 2]))
        >>> [len(batch) for batch in sampler.meta_epoch(tasks_per_batch=4)]
        [2, 2, 2, 2]
    """

    def __init__(
        self,
        positives: torch.Tensor,
        negatives: torch.Tensor,
        *,
        lambda_dist: float = 0.5,
        k_query: float = 1.0,
        num_query_points: int = 128,
        num_pool_positives: int = 1024,
        num_pool_negatives: int = 1024,
        adaptation_batch_size: int = 64,
        outer_batch_size: int | None = 64,
        outer_sampling: Literal["kernel", "uniform"] = "kernel",
        adaptation_sampling: Literal["uniform", "kernel"] = "uniform",
        queries_from: Literal["negatives", "both"] = "negatives",
        balance: bool = True,
    ) -> None:
        positives, negatives = check_labelled_sets(positives, negatives, positives.shape[-1] if positives.ndim else 0)
        self.lambda_dist = check_positive("lambda_dist", lambda_dist)
        self.k_query = check_positive("k_query", k_query)
        self.num_query_points = check_int("num_query_points", num_query_points)
        self.adaptation_batch_size = check_int("adaptation_batch_size", adaptation_batch_size)
        if outer_batch_size is not None:
            check_int("outer_batch_size", outer_batch_size)
        if outer_sampling not in ("kernel", "uniform"):
            raise ValueError(f"outer_sampling must be 'kernel' or 'uniform', got {outer_sampling!r}.")
        if queries_from not in ("negatives", "both"):
            raise ValueError(f"queries_from must be 'negatives' or 'both', got {queries_from!r}.")
        if adaptation_sampling not in ("uniform", "kernel"):
            raise ValueError(f"adaptation_sampling must be 'uniform' or 'kernel', got {adaptation_sampling!r}.")
        self.outer_sampling, self.adaptation_sampling = outer_sampling, adaptation_sampling
        if balance:
            check_int("num_pool_positives", num_pool_positives)
            check_int("num_pool_negatives", num_pool_negatives)
            pos = positives[torch.randint(len(positives), (num_pool_positives,))]
            neg = negatives[torch.randint(len(negatives), (num_pool_negatives,))]
        else:
            pos, neg = positives, negatives
        self.pool_inputs = torch.cat([pos, neg])
        self.pool_labels = torch.cat([pos.new_ones(len(pos)), neg.new_zeros(len(neg))])
        n = len(self.pool_inputs)
        self.outer_batch_size = n - 1 if outer_batch_size is None else outer_batch_size
        if outer_sampling == "uniform" and self.outer_batch_size > n:
            raise ValueError(
                f"outer_batch_size must be <= the pool size {n} for uniform sampling, got {outer_batch_size}."
            )
        if queries_from == "negatives":
            self.query_pool = negatives[torch.randint(len(negatives), (num_query_points,))]
        else:
            half = num_query_points // 2
            self.query_pool = torch.cat(
                [
                    negatives[torch.randint(len(negatives), (num_query_points - half,))],
                    positives[torch.randint(len(positives), (half,))],
                ]
            )

    @property
    def pool_size(self) -> int:
        return len(self.pool_inputs)

    def sample_tasks(self, points: torch.Tensor) -> TensorDict:
        """Both tasks (labels 0 and 1) of each query point in ``points`` (``[P, d]``), as a ``[P, 2]`` TensorDict."""
        pool_x, pool_y, n = self.pool_inputs, self.pool_labels, self.pool_size
        p, d = points.shape
        t = 2 * p
        xq = points.repeat_interleave(2, dim=0)  # task order: (point 0, y=0), (point 0, y=1), (point 1, y=0), ...
        yq = torch.arange(2, dtype=pool_x.dtype).repeat(p)
        ones = pool_x.new_ones(t, 1)

        kw = None
        if "kernel" in (self.adaptation_sampling, self.outer_sampling):
            kw = kernel_weights(pool_x, xq[:, None], self.lambda_dist)  # [t, n]

        # Adaptation set: query + (b - 1) pool points, fresh per task.
        m = min(self.adaptation_batch_size - 1, n)
        if self.adaptation_sampling == "uniform":  # without replacement, the authors' draw
            idx = torch.rand(t, n).argsort(dim=-1)[:, :m]
            w_in = query_importance_weight(n, self.adaptation_batch_size, self.k_query)
            aw_pool = kernel_weights(pool_x[idx], xq[:, None], self.lambda_dist)
        else:  # with replacement, proportional to the kernel: an estimate of the full-pool step
            m = self.adaptation_batch_size - 1
            idx, weight = draw_by_kernel(kw, m)
            w_in = self.k_query
            aw_pool = weight.expand(t, m)
        ax = torch.cat([xq[:, None], pool_x[idx]], dim=1)
        ay = torch.cat([yq[:, None], pool_y[idx]], dim=1)
        aw = torch.cat([ones * w_in, aw_pool], dim=1)

        # Outer set: query with its proposed label + outer_batch_size pool points.
        k = self.outer_batch_size
        if self.outer_sampling == "uniform":
            oidx = torch.rand(t, n).argsort(dim=-1)[:, :k]
            ow_pool = kernel_weights(pool_x[oidx], xq[:, None], self.lambda_dist)
            w_out = query_importance_weight(n, k, self.k_query)
        else:
            oidx, weight = draw_by_kernel(kw, k)
            ow_pool = weight.expand(t, k)
            w_out = query_importance_weight(n, max(n - 1, 1), self.k_query)
        ox = torch.cat([xq[:, None], pool_x[oidx]], dim=1)
        oy = torch.cat([yq[:, None], pool_y[oidx]], dim=1)
        ow = torch.cat([ones * w_out, ow_pool], dim=1)

        td = TensorDict(
            {
                "query": xq,
                "query_label": yq,
                "adaptation_input": ax,
                "adaptation_label": ay,
                "adaptation_weight": aw,
                "outer_input": ox,
                "outer_label": oy,
                "outer_weight": ow,
            },
            batch_size=[t],
        )
        return td.reshape(p, 2)

    def sample(self, num_points: int) -> TensorDict:
        """Tasks of ``num_points`` query points drawn with replacement from the query pool (``[num_points, 2]``)."""
        check_int("num_points", num_points)
        return self.sample_tasks(self.query_pool[torch.randint(len(self.query_pool), (num_points,))])

    def meta_epoch(self, tasks_per_batch: int) -> Iterator[TensorDict]:
        """One pass over the shuffled query pool: meta-batches of ``tasks_per_batch // 2`` points x both labels."""
        check_int("tasks_per_batch", tasks_per_batch, minimum=2)
        if tasks_per_batch % 2:
            raise ValueError(
                f"tasks_per_batch must be even (every point comes with both labels), got {tasks_per_batch}."
            )
        order = torch.randperm(len(self.query_pool))
        step = tasks_per_batch // 2
        for start in range(0, len(order), step):
            yield self.sample_tasks(self.query_pool[order[start : start + step]])
