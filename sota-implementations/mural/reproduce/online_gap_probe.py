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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # sota-implementations/mural: utils
import cnml_fidelity as cf
import torch
from torchrl_mural.training.fidelity import cnml_fidelity
from utils import make_classifier, make_env


def main(argv: list[str]) -> None:
    run, epoch = Path(argv[0]), int(argv[1])
    variants = argv[2].split(",") if len(argv) > 2 else ["online", "online+16", "warm_newadam160", "fresh160", "fresh_equal"]
    torch.set_num_threads(1)
    state, cfg, visited = cf.load_snapshot(run, epoch)
    env = make_env(cfg, batch_size=1, seed=0)
    goal = state["success_examples"]
    box = env.observation_spec[cfg.env.classifier_keys[0]].space
    low, high = box.low.reshape(-1)[:2], box.high.reshape(-1)[:2]
    free = lambda xy: ~env.is_in_wall(xy)  # noqa: E731
    n_neg = int(cfg.classifier.negatives_per_fit)
    equal = int(cfg.classifier.initial_fit_steps) + int(cfg.classifier.fit_steps) * (epoch - 1)

    def negatives():
        return visited[torch.randint(len(visited), (n_neg,))]

    def online():
        m = make_classifier(cfg, env); m.load_state_dict(state["classifier"]); return m

    out = {}
    for v in variants:
        torch.manual_seed(0); t0 = time.perf_counter()
        if v == "online":
            m = online()
        elif v.startswith("online+"):
            m = online(); m.fit(goal, negatives(), num_steps=int(v.split("+")[1]))
        elif v.startswith("warm_newadam"):
            m = online(); m.optimizer = torch.optim.Adam(m.network.parameters(), lr=m.optimizer.param_groups[0]["lr"])
            m.fit(goal, negatives(), num_steps=int(v[len("warm_newadam"):]))
        elif v.startswith("fresh"):
            steps = equal if v == "fresh_equal" else int(v[len("fresh"):])
            m = make_classifier(cfg, env)
            # equal-length fit: same number of fit calls as the run (one 160-step, then 16-step calls), fixed data
            if v == "fresh_equal":
                m.fit(goal, negatives(), num_steps=int(cfg.classifier.initial_fit_steps))
                for _ in range(epoch - 1):
                    m.fit(goal, negatives(), num_steps=int(cfg.classifier.fit_steps))
            else:
                m.fit(goal, negatives(), num_steps=steps)
        fit_s = time.perf_counter() - t0
        g = torch.Generator().manual_seed(0); torch.manual_seed(0)
        r = cnml_fidelity(m, goal, visited, low=low, high=high, bins=int(cfg.eval.picture_resolution), free=free, generator=g)
        row = {k: round(x, 3) if isinstance(x, float) else x for k, x in r.row().items()}
        out[v] = row
        print(run.parent.parent.name, run.name, epoch, v, row, f"fit {fit_s:.0f}s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
