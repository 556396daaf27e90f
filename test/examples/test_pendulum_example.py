"""examples/pendulum_from_examples.py at a tiny budget: every placement with SAC, PPO, and a ParallelEnv."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pendulum_from_examples.py"
TINY = [
    "--frames",
    "400",
    "--frames-per-epoch",
    "200",
    "--updates-per-epoch",
    "8",
    "--hidden",
    "32",
    "--classifier-hidden",
    "32",
    "32",
    "--pool",
    "64",
    "64",
]


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("pendulum_from_examples", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_upright_examples_are_successes(example):
    x = example.upright_examples(100)
    assert x.shape == (100, 3) and example.upright_share(x) == 1.0


@pytest.mark.parametrize(
    "args",
    [
        ["--placement", "refresh"],
        ["--algo", "ppo", "--placement", "env"],
        pytest.param(["--placement", "env"], marks=pytest.mark.slow),
        pytest.param(["--placement", "collector"], marks=pytest.mark.slow),
        pytest.param(["--placement", "replay_buffer", "--parallel-envs", "2"], marks=pytest.mark.slow),
        pytest.param(["--algo", "ppo", "--placement", "collector"], marks=pytest.mark.slow),
    ],
    ids=lambda a: "-".join(a).replace("--", ""),
)
def test_example_runs_and_fits_the_classifier(example, args):
    history = example.main(args + TINY)
    assert [row["epoch"] for row in history] == [0, 1]
    last = history[-1]
    # the reward is the classifier's probability, and the classifier was fit on schedule (diagnostics logged)
    assert 0.0 < last["learned_reward"] < 1.0
    assert last["classifier/p_success_goal"] > last["classifier/p_success_visited"]
    assert last["env_reward"] < 0.0  # Pendulum's own reward, kept aside


def test_ppo_refuses_a_replay_buffer_placement(example):
    with pytest.raises(SystemExit):
        example.main(["--algo", "ppo", "--placement", "refresh", *TINY])


@pytest.mark.slow
def test_readme_snippet_runs_as_written(capsys):
    readme = (EXAMPLE.parents[1] / "README.md").read_text()
    code = readme.split("<!-- readme-snippet -->", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})
    printed = [line for line in capsys.readouterr().out.splitlines() if line[:2] in ("0 ", "1 ")]  # not logs
    assert [line.split(" ", 1)[0] for line in printed] == ["0", "1"]
    assert "classifier/p_success_goal" in printed[-1]
