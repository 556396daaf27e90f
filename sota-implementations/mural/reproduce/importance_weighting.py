"""Fig. 10 of the appendix: adapting to a query with and without importance weighting.

    python sota-implementations/mural/reproduce/importance_weighting.py          # full mode, under a minute
    python sota-implementations/mural/reproduce/importance_weighting.py --fast --out /tmp/iw

A classifier is first fitted (MLE) on a zigzag dataset (visited states labelled 0, goal examples labelled 1); then
the query ``(x_q, y=1)``, a visited state deep in the first corridor, is added and the augmented dataset is fitted
by minibatch SGD in passes of ``ceil(N / b)`` minibatches of ``b`` points:

* **without importance weighting**: the query is one more point of the shuffled dataset, so it is in one minibatch
  per pass (loss spikes there);
* **with importance weighting** (``torchrl_mural.nml.kernels.query_importance_weight``): every minibatch holds the
  query at weight ``1 / ceil(N / b)``, so one pass optimises exactly the same augmented objective.

Both start from the same network and see the same minibatches of dataset points. Recorded per step: the loss on
the whole augmented dataset ("batch loss") and the query point's loss, over several seeds. Writes
``importance_weighting_fig10.png`` and ``importance_weighting.csv`` under ``--out``.
"""

from __future__ import annotations

import argparse
import copy
import csv
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from torchrl_mural.envs import PointMazeEnv  # noqa: E402
from torchrl_mural.nml import MLEClassifier  # noqa: E402
from torchrl_mural.nml.kernels import query_importance_weight  # noqa: E402

REPO = Path(__file__).resolve().parents[3]


def dataset(n_visited: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    env = PointMazeEnv("zigzag")
    xy = torch.rand(20 * n_visited, 2, generator=g) * 8 - 4
    xy = xy[~env.is_in_wall(xy)]
    visited = env.observe(xy[env.maze_distance(xy) >= 9.0][:n_visited])
    goals = env.goal_examples(150, generator=g)
    x = torch.cat([visited, goals])
    y = torch.cat([torch.zeros(len(visited)), torch.ones(len(goals))])
    query = torch.tensor([[-3.0, -1.0]])  # first corridor, surrounded by visited (label-0) states
    return x, y, query


def adapt(net, x, y, xq, yq, *, weighted: bool, steps: int, batch: int, lr: float, seed: int):
    """Minibatch SGD on the augmented dataset; returns per-step (augmented-dataset loss, query loss)."""
    net = copy.deepcopy(net)
    opt = torch.optim.SGD(net.parameters(), lr=lr)
    n = len(x)
    g = torch.Generator().manual_seed(seed)
    w_q = query_importance_weight(n, batch)
    full_x, full_y = torch.cat([x, xq]), torch.cat([y, yq])
    batch_losses, query_losses = [], []
    order = torch.empty(0, dtype=torch.long)
    for _ in range(steps):
        if len(order) == 0:  # a new pass: shuffle dataset (+ the query when it is just one more point)
            order = torch.randperm(n if weighted else n + 1, generator=g)
        idx, order = order[:batch], order[batch:]
        logits = net(full_x[idx])
        losses = F.binary_cross_entropy_with_logits(logits, full_y[idx], reduction="none")
        if weighted:
            q_loss = F.binary_cross_entropy_with_logits(net(xq), yq)
            # Per pass: the sum of the dataset losses + the query loss once (w_q in each of the ceil(n / b)
            # minibatches); the same 1 / b normalisation as the unweighted mean, so both optimise one objective.
            loss = (losses.sum() + w_q * q_loss) / len(idx)
        else:
            loss = losses.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            batch_losses.append(float(F.binary_cross_entropy_with_logits(net(full_x), full_y)))
            query_losses.append(float(F.binary_cross_entropy_with_logits(net(xq), yq)))
    return batch_losses, query_losses


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "reproduce")
    parser.add_argument("--seeds", type=int, default=None)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    n_visited, steps, seeds = (150, 150, 3) if args.fast else (150, 600, 5)
    seeds = args.seeds or seeds
    batch, lr = 16, 0.5
    x, y, xq = dataset(n_visited, 0)
    yq = torch.ones(1)
    torch.manual_seed(0)
    clf = MLEClassifier(2, hidden_sizes=(64, 64), lr=1e-3, weight_decay=0.0)
    clf.fit(x[y == 1], x[y == 0], num_steps=300)
    net = torch.nn.Sequential(*clf.net, torch.nn.Flatten(0))  # the success logit f(x), [n, 2] -> [n]
    curves = {}
    for weighted in (False, True):
        runs = [
            adapt(net, x, y, xq, yq, weighted=weighted, steps=steps, batch=batch, lr=lr, seed=s) for s in range(seeds)
        ]
        curves[weighted] = runs

    rows = []
    for weighted, runs in curves.items():
        for s, (b, q) in enumerate(runs):
            for t, (bl, ql) in enumerate(zip(b, q)):
                rows.append(
                    {"importance_weighting": weighted, "seed": s, "step": t + 1, "batch_loss": bl, "query_loss": ql}
                )

    def roughness(values):  # mean absolute step-to-step change: the instability the figure shows
        return sum(abs(a - b) for a, b in zip(values[1:], values[:-1])) / (len(values) - 1)

    summary = {}
    for weighted, runs in curves.items():
        key = "with" if weighted else "without"
        summary[f"query_loss_roughness_{key}"] = sum(roughness(q) for _, q in runs) / len(runs)
        summary[f"batch_loss_roughness_{key}"] = sum(roughness(b) for b, _ in runs) / len(runs)
        summary[f"final_query_loss_{key}"] = sum(q[-1] for _, q in runs) / len(runs)
        summary[f"final_batch_loss_{key}"] = sum(b[-1] for b, _ in runs) / len(runs)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "importance_weighting.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for weighted, color in ((False, "tab:red"), (True, "tab:blue")):
        for s, (b, q) in enumerate(curves[weighted]):
            label = ("with" if weighted else "without") + " importance weighting" if s == 0 else None
            axes[0].plot(b, color=color, alpha=0.6, lw=1, label=label)
            axes[1].plot(q, color=color, alpha=0.6, lw=1, label=label)
    axes[0].set(title="loss on the augmented dataset", xlabel="gradient step")
    axes[1].set(title="query point loss (y = 1)", xlabel="gradient step")
    axes[1].legend()
    fig.suptitle("Fig. 10: adapting to a query with and without importance weighting")
    fig.tight_layout()
    fig.savefig(args.out / "importance_weighting_fig10.png", dpi=80)
    plt.close(fig)
    summary["seconds"] = time.perf_counter() - start
    print({k: round(v, 4) for k, v in summary.items()})
    return summary


if __name__ == "__main__":
    main()
