"""Hydra's composition gives every committed run, README command and preset x env x baseline (x classifier) the
config it had before the per-preset and per-env classifier values became Hydra specialised configs
(``conf/preset_classifier``, ``conf/preset_env_classifier``).

``data/resolved_configs.json.gz`` holds the resolved configs as the earlier config layer made them (a preset's
``classifier_by_name`` block and ``env.paper.<classifier>`` merged by the script, the command line re-read to keep
its precedence); the two keys that layer needed (``classifier_by_name``, ``apply_env_paper``) and ``env.paper`` are
left out of them. Five changes made on purpose since, recorded in the fixture: ``preset=smoke`` with
``classifier=naive_cnml`` takes 5 steps per query (``conf/preset_classifier/smoke_naive_cnml.yaml``);
``optim.loss`` resolves ``auto`` to ``lean_sac`` (``sac`` where it cannot stack the critic), which gives SACLoss's
numbers to the bit (test/objectives/test_lean_sac.py), with ``optim.lean_twin_critics: false`` (true replays the
LeanSACLoss runs made before its critics were drawn apart); and meta-NML's ``classifier.query_draw`` is ``fixed``
outside ``preset=paper`` (adaptation sets a function of the state between fits, MetaNML's default; the committed
runs made with ``resample`` replay with it pinned, ``reproduce/headline.py``); and ``env=sawyer_door`` runs with the
learner its oracle gate chose (``conf/env/sawyer_door.yaml``'s ``learner`` block: Fourier sigma 8, the oracle's
reward x100, 20k random initial steps where the preset says ``auto``; docs/tasks.md); and ``env=ant_maze`` builds
the ant with the authors' motor gear 30 (``env.task_options.actuator_gear``; docs/tasks.md).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_mural.builders import resolve_config

REPO = Path(__file__).resolve().parents[2]
BEFORE = json.loads(gzip.open(Path(__file__).parent / "data" / "resolved_configs.json.gz", "rt").read())


def _resolved(overrides: list[str]) -> dict:
    config = OmegaConf.to_container(resolve_config(compose("config", overrides=overrides)), resolve=False)
    assert config.pop("plugins") == []  # a key added since, with no effect at its default (no module imported)
    # added since, read only with optim.loss=crossq (which no earlier config could name)
    assert set(config["optim"].pop("crossq")) == {"batch_renorm_momentum", "batch_renorm_warmup", "policy_delay",
                                                  "adam_beta1"}  # fmt: skip
    return config


def _differences(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key, "<absent>"), b.get(key, "<absent>"), f"{prefix}.{key}" if prefix else key)
        return out
    return [] if a == b else [f"{prefix}: before {a!r}, now {b!r}"]


def test_the_fixture_holds_the_runs_committed_before_the_change():
    # 46 committed runs' overrides, the README's commands, and the preset grids; runs made after the change were
    # composed by the new layer and have no "before".
    assert sum(name.startswith("docs/") for name in BEFORE) == 46
    assert sum(name.startswith("README:") for name in BEFORE) >= 10


SLOW = pytest.mark.slow  # ~40 s each: every env x baseline and env x classifier of a preset


@pytest.mark.parametrize(
    "group",
    [
        "docs/",
        "README:",
        "cmdline wins",
        pytest.param("grid:preset=smoke", marks=SLOW),
        pytest.param("grid:preset=cpu", marks=SLOW),
        pytest.param("grid:preset=paper", marks=SLOW),
    ],
)
def test_composition_gives_the_configs_of_before(group):
    cases = {name: case for name, case in BEFORE.items() if name.startswith(group)}
    assert cases
    changed = {}
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        for name, case in cases.items():
            diff = _differences(case["config"], _resolved(case["overrides"]))
            if diff:
                changed[name] = diff[:5]
    assert not changed, json.dumps(changed, indent=1)[:4000]
