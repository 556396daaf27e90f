"""Meta-NML: an MLP meta-trained (MAML) so that one SGD step reaches the CNML solution of each augmented dataset."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_mural.modules.fourier import FourierFeatures
from torchrl_mural.nml.adaptation import (
    AdaptationTerm,
    PointStats,
    adapted_forward,
    func_adapted_logits,
    mlp_layers,
    point_stats,
)
from torchrl_mural.nml.base import (
    SuccessClassifier,
    check_features,
    check_fixed_encoder,
    check_int,
    check_labelled_sets,
    check_positive,
)
from torchrl_mural.nml.draws import query_offsets, systematic_draw_by_kernel, uniform_subsets
from torchrl_mural.nml.kernels import draw_by_kernel, kernel_weights, pairwise_kernel_weights, query_importance_weight
from torchrl_mural.nml.meta_training import meta_train
from torchrl_mural.nml.mle import make_mlp

__all__ = ["ADAPTATION_MODES", "EARLIER_DEFAULTS", "QUERY_DRAWS", "MetaNML", "default_input_encoder"]

# Probabilities are clamped into the open interval (0, 1) promised by SuccessClassifier.
_EPS = 1e-6
# The constructor defaults that the committed benchmark and appendix tables were measured with, before the defaults
# became the training script's: pass them to remake those tables as they were.
EARLIER_DEFAULTS = {
    "hidden_sizes": (2048, 2048),
    "num_pool_negatives": 1024,
    "adaptation_mode": "shared",
    "query_draw": "resample",
    "input_encoder": None,
}
ADAPTATION_MODES = ("kernel", "shared", "per_query", "full")
QUERY_DRAWS = ("fixed", "resample")


def default_input_encoder(in_features: int) -> nn.Module:
    """The input encoding of ``input_encoder="fourier"``: 32 fixed random Fourier features (σ = 1, seed 0) plus
    the raw input, the training script's ``classifier.encoding=fourier``."""
    return FourierFeatures(in_features, 32, sigma=1.0, seed=0)


class MetaNML(SuccessClassifier):
    """Meta-learned conditional NML success classifier (MURAL, Li et al., 2021, https://arxiv.org/abs/2107.07184).

    An MLP with two logits (softmax over {fail, success}) whose parameters θ are meta-trained with MAML
    (:class:`~torchrl_mural.objectives.MetaNMLLoss`) on tasks "dataset augmented with ``(x_q, y)``", so that at query
    time one SGD step per label gives ``p_metaNML(1|x) = p_θ1(1|x) / (p_θ0(0|x) + p_θ1(1|x))`` (appendix A.2).

    **Query time** (:meth:`p_success`) is batched over all queries and both labels (chunks over queries only bound
    memory). The adaptation set of a query is the query with its proposed label, at importance weight
    ``query_importance_weight(N, adaptation_batch_size, k_query)``, plus kernel-weighted points of the *context*: the
    pool of the last :meth:`fit` (1024 goal examples + 4096 visited states), or one given with :meth:`set_context`.
    ``adaptation_mode`` selects the points:

    * ``"kernel"`` (default): for every query, ``adaptation_batch_size − 1`` context points drawn
      ``∝ K(x_i, x_q)``, each weighted ``Σ_i K(x_i, x_q) / (adaptation_batch_size − 1)``, query weight
      ``k_query``: an unbiased estimate of the ``"full"`` step with its exact normaliser, and meta-training draws
      its adaptation sets the same way. Not the authors' estimator: with a large context a uniform subset of 63
      points rarely holds a query's neighbours (a goal example's subset holds ≤ 1 goal example in ~1 call of 9 at
      1024 + 16384 points, and p on the goal examples then drops to ~0.5 for the whole call); the kernel draw
      spends every point where the weight is (docs/deviations.md). Labels cost ~6x the shared draw's: the training
      script uses it where the reward is read from a grid (a few thousand queries per fit) and ``"shared"`` where
      it relabels a whole replay buffer;
    * ``"per_query"``: a uniform ``adaptation_batch_size − 1`` subset for every query (the authors' estimator);
    * ``"shared"``: one uniform subset shared by all queries, each query keeping its own kernel weights. Each
      query's adaptation set has exactly the per-query distribution; only the noise is correlated across queries.
      It is ~5x cheaper than ``"per_query"`` at (2048, 2048);
    * ``"full"``: the whole context, kernel-weighted, as one deterministic batch (query weight ``k_query``).

    ``query_draw`` says when those random subsets are drawn. ``"fixed"`` (default): once per context (each
    :meth:`fit` / :meth:`set_context`), as a function of the query's value (:mod:`torchrl_mural.nml.draws`; the
    kernel draw is systematic sampling), so between two fits the same state gets the same reward in every call,
    batch and placement (up to float rounding) and each query keeps its adaptation set's distribution.
    ``"resample"``: a fresh draw on every call (multinomial for the kernel draw), so two calls on the same state
    differ by sampling noise (the authors' per-call draw; the committed headline runs were made with it).

    Before any fit and without a context, each label adapts on the query alone with weight 1, as the authors'
    code does before its first meta-training (RL epoch 0).

    One step uses the exact low-rank path (:mod:`torchrl_mural.nml.adaptation`); ``adapt_steps > 1`` (or
    ``method="func"``) the ``torch.func`` reference, taking every step on the same adaptation set.

    Deviations from the authors' code: inner step 0.1 and meta-training queries from both classes by default (they
    use 0.01 and visited states only on the mazes; ``preset=paper`` keeps theirs); (512, 512) hidden units, 4096
    visited states in the pool, Fourier-encoded inputs and the kernel draw by default (the configuration that
    solves the point mazes on 2 CPU cores, docs/results.md; theirs: (2048, 2048), 1024, raw inputs, per-query
    uniform subsets); adaptation sets fixed per fit rather than redrawn per call; both labels for every
    meta-training point (their parity bug gave each point one label twice); the outer loss is a cheap estimate by
    default (``outer_batch_size=64``, kernel-sampled; the authors' 2047 uniform points are ``outer_batch_size=None,
    outer_sampling="uniform"``); the context pool is drawn once per fit/``set_context``, not for every reward call; the
    adaptation minibatch is shared across the queries of a call by default. Call ``torch.set_flush_denormal(True)`` at
    process start: clustered data makes
    kernel products underflow into float32 denormals, slowing CPU meta-training 2.5-3x.

    Args:
        in_features (int): input dimension d.

    Keyword Args:
        hidden_sizes (Sequence[int], optional): hidden widths. Defaults to ``(512, 512)`` (the paper: ``(2048,
            2048)`` on the mazes, ``preset=paper``).
        lambda_dist (float, optional): kernel width λ_dist of eq. 13. Defaults to ``0.5``.
        k_query (float, optional): multiplier of the query weight. Defaults to ``1.0``.
        inner_lr (float, optional): inner SGD step size. Defaults to ``0.1`` (the authors: ``0.01``, which keeps the
            ordering but gives a weak count-like contrast, docs/deviations.md).
        outer_lr (float, optional): Adam learning rate of meta-training. Defaults to ``1e-3``.
        adapt_steps (int, optional): SGD steps at query time and in meta-training. Defaults to ``1``.
        adaptation_batch_size (int, optional): adaptation set size, query included. Defaults to ``64``.
        outer_batch_size (int, optional): pool points per outer set; ``None`` = the authors' ``N − 1``. Defaults to
            ``64``.
        outer_sampling (str, optional): ``"kernel"`` or ``"uniform"`` (see the sampler). Defaults to ``"kernel"``.
        adaptation_mode (str, optional): ``"kernel"``, ``"shared"``, ``"per_query"`` or ``"full"``. Defaults to
            ``"kernel"``.
        query_draw (str, optional): ``"fixed"`` (adaptation sets a function of the query, drawn once per context)
            or ``"resample"`` (a fresh draw per call). Defaults to ``"fixed"``.
        first_order (bool, optional): first-order MAML in meta-training. Defaults to ``False`` (second order).
        num_query_points (int, optional): meta-training query points per meta-epoch. Defaults to ``128``.
        num_pool_positives (int, optional): goal examples in the pool. Defaults to ``1024``.
        num_pool_negatives (int, optional): visited states in the pool. Defaults to ``4096`` (the authors: ``1024``;
            a denser context gives visited states a lower p).
        tasks_per_step (int, optional): tasks per Adam update (even; the authors accumulate 16). Defaults to ``16``.
        queries_from (str, optional): draw meta-training queries from the ``"negatives"`` only (the authors, mazes)
            or from ``"both"`` classes (their Ant setting). Defaults to ``"both"``: with queries from visited states
            only, nothing constrains how the model adapts at the goal examples and a warm-started online classifier
            loses p(goal) ≈ 1 within tens of epochs (docs/experiments/cnml-fidelity.md).
        method (str, optional): ``"auto"``, ``"lowrank"`` or ``"func"`` for query-time adaptation. Defaults to
            ``"auto"``.
        query_chunk_size (int, optional): queries per chunk at query time. Defaults to a memory-based choice.
        input_encoder (nn.Module or str, optional): a fixed encoding of the inputs in front of the MLP (e.g.
            :class:`~torchrl_mural.modules.FourierFeatures`, which must then have an ``out_features``); the kernel
            of eq. 13 stays on the raw inputs. ``"fourier"``: :func:`default_input_encoder` (σ = 1 suits inputs
            of magnitude ~1-10 such as maze coordinates; pass your own ``FourierFeatures(d, 32, sigma=...)`` for
            other scales); ``None``: raw inputs (the paper). Not in the paper (see docs/deviations.md). Defaults to
            ``"fourier"``.

    Examples:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> model = MetaNML(2, hidden_sizes=(32, 32), num_pool_positives=64, num_pool_negatives=64, num_query_points=16)
        >>> model = model.fit(torch.randn(20, 2) + 3.0, torch.randn(100, 2), num_steps=4)
        >>> x = torch.randn(5, 3, 2)
        >>> p = model.p_success(x)
        >>> p.shape, bool(((p > 0) & (p < 1)).all())
        (torch.Size([5, 3]), True)
        >>> bool(torch.allclose(p[1:], model.p_success(x[1:]), atol=1e-6))  # a function of the state between fits
        True
    """

    def __init__(
        self,
        in_features: int,
        *,
        hidden_sizes: Sequence[int] = (512, 512),
        lambda_dist: float = 0.5,
        k_query: float = 1.0,
        inner_lr: float = 0.1,
        outer_lr: float = 1e-3,
        adapt_steps: int = 1,
        adaptation_batch_size: int = 64,
        outer_batch_size: int | None = 64,
        outer_sampling: Literal["kernel", "uniform"] = "kernel",
        adaptation_mode: Literal["kernel", "shared", "per_query", "full"] = "kernel",
        query_draw: Literal["fixed", "resample"] = "fixed",
        first_order: bool = False,
        num_query_points: int = 128,
        num_pool_positives: int = 1024,
        num_pool_negatives: int = 4096,
        tasks_per_step: int = 16,
        queries_from: Literal["negatives", "both"] = "both",
        method: Literal["auto", "lowrank", "func"] = "auto",
        query_chunk_size: int | None = None,
        input_encoder: nn.Module | Literal["fourier"] | None = "fourier",
    ) -> None:
        super().__init__()
        self.in_features = check_int("in_features", in_features)
        self.lambda_dist = check_positive("lambda_dist", lambda_dist)
        self.k_query = check_positive("k_query", k_query)
        self.inner_lr = check_positive("inner_lr", inner_lr)
        self.outer_lr = check_positive("outer_lr", outer_lr)
        self.adapt_steps = check_int("adapt_steps", adapt_steps)
        self.adaptation_batch_size = check_int("adaptation_batch_size", adaptation_batch_size)
        self.outer_batch_size = None if outer_batch_size is None else check_int("outer_batch_size", outer_batch_size)
        self.num_query_points = check_int("num_query_points", num_query_points)
        self.num_pool_positives = check_int("num_pool_positives", num_pool_positives)
        self.num_pool_negatives = check_int("num_pool_negatives", num_pool_negatives)
        self.tasks_per_step = check_int("tasks_per_step", tasks_per_step, minimum=2)
        if tasks_per_step % 2:
            raise ValueError(f"tasks_per_step must be even (each point comes with both labels), got {tasks_per_step}.")
        for name, value, allowed in (
            ("outer_sampling", outer_sampling, ("kernel", "uniform")),
            ("adaptation_mode", adaptation_mode, ADAPTATION_MODES),
            ("query_draw", query_draw, QUERY_DRAWS),
            ("queries_from", queries_from, ("negatives", "both")),
            ("method", method, ("auto", "lowrank", "func")),
        ):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}.")
        if method == "lowrank" and adapt_steps != 1:
            raise ValueError(f"method='lowrank' is exact for one SGD step only, got adapt_steps={adapt_steps}.")
        self.outer_sampling, self.adaptation_mode, self.queries_from = outer_sampling, adaptation_mode, queries_from
        self.query_draw = query_draw
        self.method = method
        self.first_order = bool(first_order)
        self.query_chunk_size = None if query_chunk_size is None else check_int("query_chunk_size", query_chunk_size)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        if isinstance(input_encoder, str):
            if input_encoder != "fourier":
                raise ValueError(f"input_encoder must be an nn.Module, 'fourier' or None, got {input_encoder!r}.")
            input_encoder = default_input_encoder(self.in_features)
        self.input_encoder = check_fixed_encoder(input_encoder)
        width = in_features
        if self.input_encoder is not None:
            width = getattr(self.input_encoder, "out_features", None)
            if not isinstance(width, int) or width < 1:
                raise ValueError("input_encoder must say its output width as an integer attribute out_features.")
        self.network = make_mlp(width, self.hidden_sizes, 2)
        # Created once: weights AND Adam state persist across fit calls (warm start, appendix A.2.3). The model
        # keeps the optimizer so that its state_dict is complete for a checkpoint; the loop is meta_train's.
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=outer_lr)
        self.context_inputs: torch.Tensor | None = None
        self.context_labels: torch.Tensor | None = None
        # query_draw="fixed": per-context randomness behind every adaptation set (redrawn with each context)
        self.draw_noise: torch.Tensor | None = None  # [N] uniforms, one per context point
        self.draw_seed: torch.Tensor | None = None  # int64 scalar: the seed of the query hash
        self._stats_cache: tuple[tuple, PointStats] | None = None

    # ------------------------------------------------------------------ meta-training
    @property
    def default_fit_steps(self) -> int:
        """One meta-epoch per RL epoch (both labels of ``num_query_points`` points, ``tasks_per_step`` a step):
        16 at the defaults, the authors' schedule."""
        return max(1, 2 * self.num_query_points // self.tasks_per_step)

    @property
    def default_initial_fit_steps(self) -> int:
        """Ten meta-epochs for the first fit (the authors, at RL epoch 0): 160 at the defaults."""
        return 10 * self.default_fit_steps

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor, *, num_steps: int) -> MetaNML:
        """Meta-train for ``num_steps`` Adam updates on tasks drawn from ``positives`` and ``negatives``; warm start.

        Each call draws a fresh pool and query pool (the authors' once-per-RL-epoch draw), runs ``num_steps``
        updates of ``tasks_per_step`` tasks each (passes over the shuffled query pool, i.e. meta-epochs, wrap
        around; one meta-epoch of 128 points x 2 labels is 16 updates), and keeps the pool as the context. The
        authors run 10 meta-epochs (``num_steps=160``) after RL epoch 0 and one (``num_steps=16``) after each later
        epoch.

        Args:
            positives (Tensor): ``[N+, d]`` success examples.
            negatives (Tensor): ``[N-, d]`` visited states.

        Keyword Args:
            num_steps (int): number of outer (Adam) updates.

        Returns:
            ``self``.
        """
        check_int("num_steps", num_steps)
        positives, negatives = check_labelled_sets(positives, negatives, self.in_features, self.param_device)
        if len(positives) < 2:
            raise ValueError(
                f"MetaNML.fit needs at least 2 success examples, got positives of shape {tuple(positives.shape)}: "
                "every positive of the meta-training pool would be the same point."
            )
        if len(negatives) < self.adaptation_batch_size and self.adaptation_mode != "full":
            raise ValueError(
                f"MetaNML.fit got {len(negatives)} negatives, fewer than adaptation_batch_size="
                f"{self.adaptation_batch_size} (the points of one adaptation set); collect more visited states first "
                "(adaptation_mode='full' adapts on the whole pool and takes any number)."
            )
        return meta_train(self, positives, negatives, num_steps=num_steps)

    def use_fitted_pool(self, inputs: torch.Tensor, labels: torch.Tensor) -> MetaNML:
        """Keep a meta-training pool (``[n, d]`` inputs, ``[n]`` 0/1 labels) as the context queries adapt on."""
        if inputs.ndim != 2 or inputs.shape[-1] != self.in_features or labels.shape != inputs.shape[:1]:
            raise ValueError(
                f"the pool must be inputs [n, {self.in_features}] and labels [n], got {tuple(inputs.shape)} and "
                f"{tuple(labels.shape)}."
            )
        self.context_inputs, self.context_labels = inputs, labels
        self._new_draw()
        return self

    def _new_draw(self) -> None:
        """With ``query_draw="fixed"``, draw the randomness of this context's adaptation sets (global RNG)."""
        self._stats_cache = None
        if self.query_draw != "fixed" or self.context_inputs is None:
            self.draw_noise = self.draw_seed = None
            return
        self.draw_noise = torch.rand(len(self.context_inputs), dtype=torch.float64, device=self.context_inputs.device)
        self.draw_seed = torch.randint(2**31, ())

    # ------------------------------------------------------------------ state
    def _extra_tensors(self) -> dict:
        return {
            "context_inputs": self.context_inputs,
            "context_labels": self.context_labels,
            "draw_noise": self.draw_noise,
            "draw_seed": self.draw_seed,
        }

    def _set_extra_tensors(self, tensors: dict) -> None:
        self.context_inputs, self.context_labels = tensors["context_inputs"], tensors["context_labels"]
        self.draw_noise, self.draw_seed = tensors.get("draw_noise"), tensors.get("draw_seed")
        self._stats_cache = None
        if self.query_draw == "fixed" and self.context_inputs is not None and self.draw_noise is None:
            self._new_draw()  # a state saved with query_draw="resample" (or before fixed draws existed)

    def set_context(self, positives: torch.Tensor, negatives: torch.Tensor, *, balance: bool = True) -> MetaNML:
        """Set the labelled points that queries adapt on.

        Args:
            positives (Tensor): ``[N+, d]`` success examples; negatives ``[N-, d]`` visited states.

        Keyword Args:
            balance (bool, optional): draw the balanced pool of ``num_pool_positives + num_pool_negatives`` points
                with replacement (the authors' meta-test-style sample); ``False`` uses the sets as given
                (e.g. to compare with naive CNML on exactly that dataset). Defaults to ``True``.
        """
        positives, negatives = check_labelled_sets(positives, negatives, self.in_features, self.param_device)
        if balance:
            positives = positives[torch.randint(len(positives), (self.num_pool_positives,))]
            negatives = negatives[torch.randint(len(negatives), (self.num_pool_negatives,))]
        dtype = self._dtype()
        self.context_inputs = torch.cat([positives, negatives]).to(dtype)
        self.context_labels = torch.cat([positives.new_ones(len(positives)), negatives.new_zeros(len(negatives))]).to(
            dtype
        )
        self._new_draw()
        return self

    def clear_context(self) -> MetaNML:
        """Forget the context: queries then adapt on themselves alone (the authors' behaviour before any fit)."""
        self.context_inputs = self.context_labels = None
        self._new_draw()
        return self

    # ------------------------------------------------------------------ predictions
    @property
    def param_dtype(self) -> torch.dtype:
        """The dtype of the network's parameters (inputs are cast to it)."""
        return self._dtype()

    def _dtype(self) -> torch.dtype:
        return self.network[0].weight.dtype

    def _encode(self, x: torch.Tensor) -> torch.Tensor:
        """What the MLP sees: the input encoding of ``x`` (``x`` itself without one)."""
        return x if self.input_encoder is None else self.input_encoder(x).to(x.dtype)

    def _inputs(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Size]:
        x = check_features(x, self.in_features, "x", self.param_device)
        return x.reshape(-1, self.in_features).to(self._dtype()), x.shape[:-1]

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Unadapted logits ``f_θ(x)``, shape ``[..., 2]`` (diagnostics)."""
        xf, shape = self._inputs(x)
        with torch.no_grad():
            return self.network(self._encode(xf)).reshape(*shape, 2)

    def p_mle(self, x: torch.Tensor) -> torch.Tensor:
        """Plain success probability ``softmax(f_θ(x))[1]`` without adaptation, shape ``[...]``."""
        return F.softmax(self.logits(x), dim=-1)[..., 1].clamp(_EPS, 1 - _EPS)

    def p_success(self, x: torch.Tensor) -> torch.Tensor:
        """Meta-NML success probability ``p_θ1(1|x) / (p_θ0(0|x) + p_θ1(1|x))``, shape ``[...]``, in (0, 1)."""
        lp = self.nml_log_probs(x)
        return torch.sigmoid(lp[..., 1] - lp[..., 0]).clamp(_EPS, 1 - _EPS)

    def nml_log_probs(self, x: torch.Tensor, *, method: Literal["lowrank", "func"] | None = None) -> torch.Tensor:
        """``log p_θy(y|x)`` for y = 0, 1 after adapting to ``(x, y)``, shape ``[..., 2]`` (unnormalised NML).

        Keyword Args:
            method (str, optional): override the adaptation implementation (``"lowrank"`` or ``"func"``); both
                consume the random stream identically, so with the same seed they see the same adaptation sets.
        """
        xf, shape = self._inputs(x)
        method = method or self.method
        if method == "auto":
            method = "lowrank" if self.adapt_steps == 1 else "func"
        if method == "lowrank" and self.adapt_steps != 1:
            raise ValueError(f"method='lowrank' is exact for one SGD step only, got adapt_steps={self.adapt_steps}.")
        if self.context_inputs is not None and self.context_inputs.dtype != xf.dtype:  # the network was cast
            self.context_inputs = self.context_inputs.to(xf.dtype)
            self.context_labels = self.context_labels.to(xf.dtype)
        q = len(xf)
        if q == 0:
            return xf.new_zeros(*shape, 2)
        with torch.no_grad():
            ctx = self.context_inputs
            mode = "none" if ctx is None else self.adaptation_mode
            m = 0 if ctx is None else min(self.adaptation_batch_size - 1, len(ctx))
            idx = None
            fixed = self.query_draw == "fixed"
            if mode == "shared":
                idx = (self.draw_noise.argsort() if fixed else torch.randperm(len(ctx)))[:m]
            elif mode == "per_query":
                if fixed:
                    idx = uniform_subsets(self.draw_noise, query_offsets(xf, int(self.draw_seed)), m)
                else:
                    idx = torch.rand(q, len(ctx)).argsort(dim=-1)[:, :m]
            elif mode == "kernel":
                m = self.adaptation_batch_size - 1  # drawn with replacement: may exceed the context size
            chunk = self._chunk_size(mode, m, method)
            workspace = {}  # gather buffers reused by every chunk of this call (PointStats.index)
            out = [
                self._chunk_log_probs(
                    xf[s : s + chunk], mode, idx if mode != "per_query" else idx[s : s + chunk], method, workspace
                )
                for s in range(0, q, chunk)
            ]
        return torch.cat(out).reshape(*shape, 2)

    def _chunk_size(self, mode: str, m: int, method: str) -> int:
        if self.query_chunk_size is not None:
            return self.query_chunk_size
        width = max((self.in_features, *self.hidden_sizes))
        if method == "func":
            return 64
        if mode in ("per_query", "kernel"):  # gathered [chunk, m, H] statistics: ~8M floats per tensor
            size = 2**23 // (max(m, 1) * width)
            if mode == "kernel":  # and the [chunk, N] kernel weights the draw is made from
                size = min(size, 2**23 // len(self.context_inputs))
            return max(1, size)
        if mode == "full":
            return max(1, 2**23 // max(len(self.context_inputs), width))
        return 1024

    def _context_stats(self, layers) -> PointStats:
        """Statistics of the whole context under θ, cached until the parameters or the context change.

        One forward and unit backward over the context (~0.14 s for 2048 points at (2048, 2048) on 2 CPU cores),
        paid by the first query call after each fit; every later call only gathers rows.
        """
        # Adam updates bump the parameters' versions; .to()/.double() swaps their storage: either invalidates.
        key = (
            tuple((t.data_ptr(), t._version, t.dtype) for pair in layers for t in pair),
            id(self.context_inputs),
            self.context_inputs._version,
        )
        if self._stats_cache is None or self._stats_cache[0] != key:
            self._stats_cache = (key, point_stats(layers, self._encode(self.context_inputs)))
        return self._stats_cache[1]

    def _query_weight(self, mode: str) -> float:
        n = len(self.context_inputs)
        # One full-batch "minibatch" covers the pool in one pass: weight k_query (the kernel draw estimates it).
        return query_importance_weight(n, n if mode in ("full", "kernel") else self.adaptation_batch_size, self.k_query)

    def _chunk_log_probs(
        self, xc: torch.Tensor, mode: str, idx: torch.Tensor | None, method: str, workspace: dict | None = None
    ) -> torch.Tensor:
        qc = len(xc)
        labels = torch.arange(2, dtype=xc.dtype)
        if mode == "none":
            pool_x = pool_y = w = None
            w_q = 1.0
        elif mode == "kernel":
            m = self.adaptation_batch_size - 1
            weights = pairwise_kernel_weights(xc, self.context_inputs, self.lambda_dist)
            if self.query_draw == "fixed":
                idx, weight = systematic_draw_by_kernel(weights, m, query_offsets(xc, int(self.draw_seed)))
            else:
                idx, weight = draw_by_kernel(weights, m)
            pool_x, pool_y = self.context_inputs[idx], self.context_labels[idx]  # [qc, m, d], [qc, m]
            w = weight.expand(qc, m)
            w_q = self._query_weight(mode)
        else:
            pool_x = self.context_inputs if idx is None else self.context_inputs[idx]  # [n, d] or [qc, m, d]
            pool_y = self.context_labels if idx is None else self.context_labels[idx]
            w = kernel_weights(pool_x if pool_x.ndim == 3 else pool_x[None], xc[:, None], self.lambda_dist)  # [qc, n]
            w_q = self._query_weight(mode)
        if method == "func":
            return self._func_log_probs(xc, pool_x, pool_y, w, w_q)

        layers = mlp_layers(self.network)
        xe = self._encode(xc)
        qs = point_stats(layers, xe)
        total = xc.new_full((qc,), w_q) if w is None else w.sum(-1) + w_q
        beta_q = (w_q / total)[:, None, None] * (qs.p[:, None] - labels)[..., None]  # [qc, 2, 1]: only y differs
        terms = [AdaptationTerm(qs.unsqueeze(1), beta_q)]
        if w is not None:
            if mode in ("per_query", "kernel"):
                ps = self._context_stats(layers).index(idx, workspace)  # [qc, m, H]
            elif mode == "full":
                ps = self._context_stats(layers).unsqueeze(0)  # [1, N, H], shared by the chunk
            else:  # the call's shared minibatch, [1, m, H]
                pad = -len(idx) % 16
                if pad:
                    # Zero-weight padding rows to a multiple of 16 points: the [.., H] x [H, m] products run
                    # ~1.5x faster on CPU at m = 64 than at 63, and a zero weight contributes exactly nothing.
                    idx = torch.cat([idx, idx[:1].expand(pad)])
                    w = torch.cat([w, w.new_zeros(qc, pad)], dim=-1)
                    pool_y = self.context_labels[idx]
                ps = self._context_stats(layers).index(idx).unsqueeze(0)
            beta_pool = (w / total[:, None] * (ps.p - pool_y))[:, None, :]  # [qc, 1, m]
            terms.append(AdaptationTerm(ps, beta_pool))
        logits = adapted_forward(layers, xe[:, None, :].expand(qc, 2, -1), terms, self.inner_lr)
        logp = F.log_softmax(logits, dim=-1)  # [qc, label adapted to, class]
        return torch.stack([logp[:, 0, 0], logp[:, 1, 1]], dim=-1)

    def _func_log_probs(self, xc, pool_x, pool_y, w, w_q) -> torch.Tensor:
        """Reference path: explicit per-(query, label) adaptation sets, torch.func over the 2*qc tasks."""
        qc, d = xc.shape
        ax = xc[:, None]
        aw = xc.new_full((qc, 1), w_q)
        ay_pool = None
        if w is not None:
            px = pool_x.expand(qc, -1, -1) if pool_x.ndim == 2 else pool_x
            ax = torch.cat([ax, px], dim=1)
            aw = torch.cat([aw, w], dim=1)
            ay_pool = pool_y.expand(qc, -1) if pool_y.ndim == 1 else pool_y
        n = ax.shape[1]
        ax2 = ax[:, None].expand(qc, 2, n, d).reshape(2 * qc, n, d)
        aw2 = aw[:, None].expand(qc, 2, n).reshape(2 * qc, n)
        yq = torch.arange(2, dtype=xc.dtype)[None, :, None].expand(qc, 2, 1)
        ay2 = yq if ay_pool is None else torch.cat([yq, ay_pool[:, None].expand(qc, 2, n - 1)], dim=-1)
        ay2 = ay2.reshape(2 * qc, n)
        ex = self._encode(xc.repeat_interleave(2, dim=0)[:, None])
        ax2 = self._encode(ax2)
        logits = func_adapted_logits(
            self.network,
            dict(self.network.named_parameters()),
            ex,
            ax2,
            ay2,
            aw2,
            inner_lr=self.inner_lr,
            steps=self.adapt_steps,
        ).reshape(qc, 2, 2)
        logp = F.log_softmax(logits, dim=-1)
        return torch.stack([logp[:, 0, 0], logp[:, 1, 1]], dim=-1)

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, hidden_sizes={self.hidden_sizes}, lambda_dist={self.lambda_dist}, "
            f"k_query={self.k_query}, inner_lr={self.inner_lr}, adapt_steps={self.adapt_steps}, "
            f"adaptation_batch_size={self.adaptation_batch_size}, adaptation_mode={self.adaptation_mode!r}, "
            f"query_draw={self.query_draw!r}, "
            f"queries_from={self.queries_from!r}"
        )
