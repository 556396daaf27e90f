"""Where a run's learned reward pays: p_NML of success on its visited states and on those states moved along chosen
features (issue 37, docs/tasks.md "The door's learned-reward runs").

    python sota-implementations/mural/reproduce/reward_probe.py --run $HOME/mural-runs/robot/sawyer_door/mural/seed0 \\
        --widest door_angle --set door_angle=0.0,0.2,0.3,0.4,0.5,0.6,0.7,0.8 --shift hand_pos=0.15

Loads a learned-reward run's snapshot (MURAL or VICE; ``--epoch``, the latest by default) as ``resume=true`` loads
it: its success classifier (meta-NML for MURAL), its success examples and the classifier inputs of every stored
transition. Then scores, one row each:

* ``visited``: ``--sample`` buffer states drawn uniformly;
* ``widest <f>``: the ``--top`` buffer states of largest feature ``f`` (``--widest``), the visited frontier along it;
* ``<f> = v``: those states (or the sample, without ``--widest``) with feature ``f`` set to ``v`` (``--set``);
* ``<f> + d``: the sample with ``d`` added to every coordinate of ``f`` (``--shift``);
* ``success examples``.

A feature is a component of the task's observation by name (``door_angle``, ``hand_pos``: the task's
``observation_keys``, where the classifier reads the concatenated ``observation``), an index (``3``) or a range
(``0:3``) of the classifier input. Each row is scored with the torch seed ``--seed``, so rows that hold the same
states give the same numbers. ``--fresh KEY=VALUE,...`` (repeatable) also scores classifiers fit anew on the
snapshot (its success examples, negatives from its buffer, ``initial_fit_steps``): one with the run's classifier
settings (the control) and one per change, e.g. ``--fresh fourier.sigma=8.0``. That tells what a classifier
setting gives apart from what the run's online schedule did. ``--out`` writes the rows as CSV.

``--visits FEATURE=e1,e2,...`` (one column) also counts where the run's stored states lie along that feature over
the run: per ``--block`` env steps of the buffer (stored in collection order until it wraps), the share of states
below ``e1``, in each ``[e_i, e_{i+1})`` and from the last edge on, and the block's largest value, e.g. the door
angle's start range, goal band and overshoot with ``--visits door_angle=0.3,0.765,0.835``; ``--visits-out``
writes those rows as CSV. ``--visits`` reads any run's buffer: on a run without a success classifier (the oracle,
SAC-sparse) it is all the probe does.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import method_runs as mr  # a sibling in reproduce/
import torch
from cnml_fidelity import fresh_classifier, load_snapshot  # a sibling in reproduce/

from torchrl_mural.builders import make_classifier, make_env, make_task
from torchrl_mural.training import latest_checkpoint


def feature_slices(cfg, task, env) -> dict[str, slice]:
    """The columns of each named observation component in the classifier input; empty where the classifier does
    not read the task's concatenated ``observation`` (a maze's position has no named parts)."""
    keys = getattr(task, "observation_keys", None)
    if list(cfg.env.classifier_keys) != ["observation"] or not keys:
        return {}
    slices, start = {}, 0
    for key in keys:
        width = int(env.observation_spec[key].shape[-1])
        slices[key] = slice(start, start + width)
        start += width
    return slices


def parse_feature(spec: str, names: dict[str, slice], width: int, *, argument: str) -> slice:
    """``spec`` (a component name, an index ``i`` or a range ``i:j`` of the classifier input) as columns."""
    if spec in names:
        return names[spec]
    try:
        bounds = [int(part) for part in spec.split(":")]
    except ValueError:
        bounds = []
    if len(bounds) == 1:
        bounds.append(bounds[0] + 1)
    if len(bounds) != 2 or not 0 <= bounds[0] < bounds[1] <= width:
        known = ", ".join(names) or "none: this classifier input has no named components"
        raise ValueError(
            f"{argument}: feature {spec!r} is neither a component name ({known}) nor an index or range i:j "
            f"within the classifier input's {width} columns."
        )
    return slice(*bounds)


def parse_assignment(text: str, names: dict[str, slice], width: int, *, argument: str) -> tuple[str, slice, list]:
    """``FEATURE=v1,v2,...`` as (feature, columns, values)."""
    feature, sep, values = text.partition("=")
    try:
        numbers = [float(v) for v in values.split(",")] if sep else []
    except ValueError:
        numbers = []
    if not numbers:
        raise ValueError(f"{argument}: expected FEATURE=v1,v2,... with numbers, got {text!r}.")
    return feature, parse_feature(feature, names, width, argument=argument), numbers


def score(model, states: torch.Tensor, label: str, seed: int, feature: slice | None = None) -> dict:
    """One row: the median and max of p_NML(success) on ``states`` (and the range of ``feature`` in them, else
    None)."""
    torch.manual_seed(seed)  # the adaptation draw: the same states give the same row
    with torch.no_grad():
        p = model.p_success(states)
    row = {"states": label, "count": len(states), "median_p": float(p.median()), "max_p": float(p.max())}
    column = states[:, feature] if feature is not None else None
    row["feature_min"] = float(column.min()) if column is not None else None
    row["feature_max"] = float(column.max()) if column is not None else None
    return row


def state_sets(visited: torch.Tensor, examples: torch.Tensor, args, names: dict[str, slice]) -> list[tuple]:
    """``(label, states, feature or None)`` for each row of the module docstring, in its order."""
    width = visited.shape[-1]
    generator = torch.Generator().manual_seed(args.seed)
    sample = visited[torch.randperm(len(visited), generator=generator)[: args.sample]]
    sets, base = [("visited", sample, None)], sample
    if args.widest is not None:
        columns = parse_feature(args.widest, names, width, argument="--widest")
        order = visited[:, columns].sum(-1).argsort(descending=True)
        base = visited[order[: args.top]]
        sets.append((f"widest {args.widest}", base, columns))
    for text in args.set:
        feature, columns, values = parse_assignment(text, names, width, argument="--set")
        for value in values:
            moved = base.clone()
            moved[:, columns] = value
            sets.append((f"{feature} = {value:g}", moved, None))
    for text in args.shift:
        feature, columns, deltas = parse_assignment(text, names, width, argument="--shift")
        for delta in deltas:
            moved = sample.clone()
            moved[:, columns] += delta
            sets.append((f"{feature} + {delta:g}", moved, None))
    return [*sets, ("success examples", examples.to(visited.dtype), None)]


def probe(models: dict, visited: torch.Tensor, examples: torch.Tensor, args, names: dict[str, slice]) -> list[dict]:
    """Every state set scored by every classifier (``{name: model}``), one row each, a classifier's rows together."""
    sets = state_sets(visited, examples, args, names)
    return [
        {"classifier": name, **score(model, states, label, args.seed, feature)}
        for name, model in models.items()
        for label, states, feature in sets
    ]


def band_labels(edges: list[float]) -> list[str]:
    """The column names of :func:`visits`' bands: ``< e1``, ``[e1, e2)``, ..., ``>= ek``."""
    inner = [f"[{low:g}, {high:g})" for low, high in zip(edges, edges[1:])]
    return [f"< {edges[0]:g}", *inner, f">= {edges[-1]:g}"]


def visits(values: torch.Tensor, edges: list[float], block: int) -> list[dict]:
    """Per block of ``block`` consecutive stored states, the share of ``values`` ``[N]`` in each band cut at
    ``edges`` (increasing; see :func:`band_labels`), the count and the largest value.

    Examples:
        >>> [r["[0.3, 0.8)"] for r in visits(torch.tensor([0.1, 0.5, 0.9, 0.2]), [0.3, 0.8], 2)]
        [0.5, 0.0]
    """
    if block < 1:
        raise ValueError(f"--block must be a positive number of env steps, got {block}.")
    if list(edges) != sorted(set(edges)):
        raise ValueError(f"--visits: the edges must increase strictly, got {edges}.")
    labels = band_labels(edges)
    rows = []
    for start in range(0, len(values), block):
        part = values[start : start + block]
        band = torch.bucketize(part, torch.tensor(edges, dtype=part.dtype), right=True)  # 0: below e1
        shares = torch.bincount(band, minlength=len(labels)).double() / len(part)
        row = {"steps_from": start, "steps_to": start + len(part), "count": len(part), "feature_max": float(part.max())}
        rows.append(row | {label: float(share) for label, share in zip(labels, shares)})
    return rows


def latest_epoch(run: Path) -> int:
    """The epoch of the run's newest complete checkpoint (``ckpt_000000170`` -> 170)."""
    latest = latest_checkpoint(run / "checkpoint")
    if latest is None:
        raise FileNotFoundError(f"--run: {run} has no complete checkpoint; give a run folder with checkpoint/.")
    return int(latest.name.removeprefix("ckpt_"))


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a run folder with checkpoint/")
    parser.add_argument("--epoch", type=int, default=None, help="the snapshot's epoch (default: the latest)")
    parser.add_argument("--sample", type=int, default=512, help="buffer states in the visited sample")
    parser.add_argument("--top", type=int, default=256, help="buffer states of largest --widest feature")
    parser.add_argument("--widest", default=None, metavar="FEATURE", help="the feature whose frontier is probed")
    parser.add_argument("--set", action="append", default=[], metavar="FEATURE=v1,v2", help="values to set")
    parser.add_argument("--shift", action="append", default=[], metavar="FEATURE=d1,d2", help="offsets to add")
    parser.add_argument(
        "--fresh",
        action="append",
        default=[],
        metavar="KEY=VALUE,...",
        help="also score a classifier fit anew on the snapshot with these classifier.* changes (and one without)",
    )
    parser.add_argument("--visits", default=None, metavar="FEATURE=e1,e2", help="where stored states lie over the run")
    parser.add_argument("--block", type=int, default=50_000, help="env steps per --visits row")
    parser.add_argument("--visits-out", type=Path, default=None, help="write the --visits rows to this CSV")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="write the rows to this CSV")
    args = parser.parse_args(argv)
    for name in ("sample", "top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be a positive number of states, got {getattr(args, name)}.")
    torch.set_num_threads(1)
    epoch = args.epoch if args.epoch is not None else latest_epoch(args.run)
    state, cfg, visited = load_snapshot(args.run, epoch)
    task = make_task(cfg)
    env = make_env(cfg, batch_size=1, seed=0, task=task)
    names = feature_slices(cfg, task, env)
    print(f"{args.run} epoch {epoch}: {len(visited)} buffer states")
    has_classifier = state.get("classifier") is not None
    if not has_classifier and args.visits is None:
        raise ValueError(
            f"--run: the snapshot of {args.run} at epoch {epoch} holds no success classifier (an oracle or sparse "
            "run); give a MURAL or VICE run, or ask for --visits alone, which reads any run's buffer."
        )
    if args.visits is not None:  # first: cheap, and its input errors come before any classifier fit
        visit_rows(visited, state, args, names)
    rows = score_snapshot(state, cfg, env, visited, args, names) if has_classifier else []
    if args.out is not None and rows:
        mr.write_rows(rows, args.out)
    return rows


def score_snapshot(state: dict, cfg, env, visited: torch.Tensor, args, names: dict[str, slice]) -> list[dict]:
    """The probe rows of the snapshot's classifier (and of ``--fresh`` fits), printed."""
    online = make_classifier(cfg, env)
    online.load_state_dict(state["classifier"])
    models, goal = {"online": online}, state["success_examples"]
    for variant in ["", *args.fresh] if args.fresh else []:  # a plain fresh fit first: the control for a change
        name = f"fresh[{variant}]" if variant else "fresh"
        models[name], seconds = fresh_classifier(cfg, env, goal, visited, variant, seed=args.seed)
        print(f"{name}: fit in {seconds:.0f} s")
    rows = probe(models, visited, goal, args, names)
    print("classifier | states | count | median p_NML(success) | max p | feature range")
    for row in rows:
        span = f"{row['feature_min']:.3f} to {row['feature_max']:.3f}" if row["feature_min"] is not None else ""
        print(
            f"{row['classifier']} | {row['states']} | {row['count']} | {row['median_p']:.4g} | {row['max_p']:.4g} | "
            f"{span}"
        )
    return rows


def visit_rows(visited: torch.Tensor, state: dict, args, names: dict[str, slice]) -> list[dict]:
    """``--visits``: the :func:`visits` rows of the snapshot's buffer, printed (and written to ``--visits-out``)."""
    feature, columns, edges = parse_assignment(args.visits, names, visited.shape[-1], argument="--visits")
    if columns.stop - columns.start != 1:
        raise ValueError(f"--visits: feature {feature!r} has {columns.stop - columns.start} columns; give one column.")
    if int(state["frames"]) != len(visited):
        raise ValueError(
            f"--visits: the buffer holds {len(visited)} states of the run's {state['frames']} env steps (it has "
            "wrapped), so its order is not the collection order; use a snapshot taken before the buffer filled."
        )
    rows = visits(visited[:, columns.start].contiguous(), edges, args.block)
    print(f"where the stored states' {feature} lies, per {args.block} env steps (shares)")
    labels = band_labels(edges)
    print("env steps | " + " | ".join(labels) + " | max")
    for row in rows:
        shares = " | ".join(f"{row[label]:.4f}" for label in labels)
        print(f"{row['steps_from']}-{row['steps_to']} | {shares} | {row['feature_max']:.3f}")
    if args.visits_out is not None:
        mr.write_rows(rows, args.visits_out)
    return rows


if __name__ == "__main__":
    main()
