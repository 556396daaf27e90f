"""Probe (issue 18): does the online schedule darken meta-NML's frontier? One snapshot, several fit schedules.

    python sota-implementations/mural/reproduce/online_gap_probe.py RUN_DIR EPOCH [online,online+16,...]

On the snapshot ``EPOCH`` of a MURAL run folder, scores with :func:`cnml_fidelity` (one line each):
``online`` (the run's classifier), ``online+K`` (K more warm-started steps), ``warm_newadamK`` (the run's
weights, a new Adam, K steps), ``freshK`` (a fresh fit of K steps) and ``fresh_equal`` (a fresh model given as many
fit calls and steps as the run made, all on the snapshot's data). A diagnostic printed to stdout, not a result file.
"""

import sys
import time
from pathlib import Path

import cnml_fidelity as cf  # a sibling in reproduce/
import torch

from torchrl_mural.builders import make_classifier, make_env
from torchrl_mural.training.fidelity import cnml_fidelity


def main(argv: list[str]) -> None:
    run, epoch = Path(argv[0]), int(argv[1])
    variants = (
        argv[2].split(",") if len(argv) > 2 else ["online", "online+16", "warm_newadam160", "fresh160", "fresh_equal"]
    )
    torch.set_num_threads(1)
    state, cfg, visited = cf.load_snapshot(run, epoch)
    env = make_env(cfg, batch_size=1, seed=0)
    goal, grid = state["success_examples"], cf.grid_of(cfg, env)
    num_negatives = int(cfg.classifier.negatives_per_fit)

    def fit(model, steps: int) -> None:
        model.fit(goal, visited[torch.randint(len(visited), (num_negatives,))], num_steps=steps)

    def online():
        model = make_classifier(cfg, env)
        model.load_state_dict(state["classifier"])
        return model

    for variant in variants:
        torch.manual_seed(0)
        t0 = time.perf_counter()
        if variant == "online":
            model = online()
        elif variant.startswith("online+"):
            model = online()
            fit(model, int(variant.removeprefix("online+")))
        elif variant.startswith("warm_newadam"):
            model = online()
            model.optimizer = torch.optim.Adam(model.network.parameters(), lr=model.optimizer.param_groups[0]["lr"])
            fit(model, int(variant.removeprefix("warm_newadam")))
        elif variant == "fresh_equal":  # the run's fit calls (one first fit, then one per epoch), on fixed data
            model = make_classifier(cfg, env)
            fit(model, int(cfg.classifier.initial_fit_steps))
            for _ in range(epoch - 1):
                fit(model, int(cfg.classifier.fit_steps))
        elif variant.startswith("fresh"):
            model = make_classifier(cfg, env)
            fit(model, int(variant.removeprefix("fresh")))
        else:
            raise ValueError(f"unknown variant {variant!r}: online, online+K, warm_newadamK, freshK or fresh_equal.")
        fit_seconds = time.perf_counter() - t0
        generator = torch.Generator().manual_seed(0)
        torch.manual_seed(0)
        report = cnml_fidelity(model, goal, visited, generator=generator, **grid)
        row = {k: round(x, 3) if isinstance(x, float) else x for k, x in report.row().items()}
        print(run.parent.parent.name, run.name, epoch, variant, row, f"fit {fit_seconds:.0f}s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
