"""How the shared uniform adaptation subset moves p on the goal examples (issue 18,
docs/experiments/cnml-fidelity.md "The kernel-proportional adaptation draw").

Loads a MURAL run's snapshot, then scores the success examples with the run's own meta-NML classifier for many
calls. With ``adaptation_mode="shared"`` every call draws one uniform subset of ``adaptation_batch_size - 1``
context points for all its queries; the table pairs the number of goal examples in that subset with the call's
mean (and minimum) p over the examples. Then the same with a fresh subset per query (``"per_query"``) and with the
kernel-proportional draw (``"kernel"``; the classifier was meta-trained for the uniform draw, so this column only
shows the noise, not what a kernel-trained classifier gives).

    python sota-implementations/mural/reproduce/shared_draw_probe.py \
        --run $HOME/mural-runs/headline/zigzag_maze/mural_region_lambda0.25/seed1 --epoch 150 --calls 40
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from cnml_fidelity import load_snapshot  # a sibling in reproduce/

from torchrl_mural.builders import make_classifier, make_env


def main(argv=None) -> list[tuple[int, float, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a run folder with checkpoint/ckpt_<epoch>")
    parser.add_argument("--epoch", type=int, required=True, help="the snapshot's epoch")
    parser.add_argument("--calls", type=int, default=40, help="calls per adaptation mode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    state, cfg, _ = load_snapshot(args.run, args.epoch)
    model = make_classifier(cfg, make_env(cfg, batch_size=1, seed=0))
    model.load_state_dict(state["classifier"])
    goal, labels = state["success_examples"], model.context_labels
    print(
        f"{args.run} epoch {args.epoch}: context {len(labels)} points, {int(labels.sum())} goal examples, "
        f"λ_dist {model.lambda_dist}, {model.adaptation_batch_size - 1} points per adaptation set"
    )
    torch.manual_seed(args.seed)
    model.adaptation_mode = "shared"
    rows = []
    for _ in range(args.calls):
        rng = torch.get_rng_state()
        subset = torch.randperm(len(labels))[: model.adaptation_batch_size - 1]  # the draw p_success makes next
        torch.set_rng_state(rng)
        p = model.p_success(goal)
        rows.append((int(labels[subset].sum()), float(p.mean()), float(p.min())))
    print("goal examples in the shared subset | calls | mean p(goal) per call (range) | lowest p of one example")
    for count in sorted({r[0] for r in rows}):
        sel = [r for r in rows if r[0] == count]
        means = [r[1] for r in sel]
        print(f"{count:2d} | {len(sel):2d} | {min(means):.3f}-{max(means):.3f} | {min(r[2] for r in sel):.3f}")
    for mode in ("per_query", "kernel"):
        model.adaptation_mode = mode
        calls = torch.stack([model.p_success(goal) for _ in range(max(1, args.calls // 8))])
        print(
            f"{mode}: mean p(goal) per call {calls.mean(1).min():.3f}-{calls.mean(1).max():.3f}, "
            f"lowest p of one example {calls.min():.3f}"
        )
    return rows


if __name__ == "__main__":
    main()
