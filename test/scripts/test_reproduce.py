"""Fast modes of the appendix reproductions under sota-implementations/mural/reproduce/."""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys

import pytest
import torch

from torchrl_mural.training.fidelity import FidelityBars


@pytest.mark.slow  # trains through the script
def test_reward_maps_fast_mode(tmp_path, reproduce_script):
    reward_maps = reproduce_script("reward_maps")
    reward_maps.main(["--fast", "--out", str(tmp_path)])
    assert (tmp_path / "reward_maps_fig11_12.png").stat().st_size > 10_000
    assert (tmp_path / "reward_maps_fig13.png").stat().st_size > 10_000
    rows = {r["map"]: r for r in csv.DictReader(open(tmp_path / "reward_maps.csv"))}
    assert all(math.isfinite(float(v)) for r in rows.values() for k, v in r.items() if k != "map")
    ideal = rows["idealized NML (16x16 counts)"]
    # Theorem 1 on this data: unvisited frontier cells hold no counts -> (0 + 1) / (0 + 0 + 2) = 0.5 exactly.
    assert float(ideal["mean_frontier"]) == pytest.approx(0.5, abs=0.02)
    assert float(ideal["mean_visited"]) < float(ideal["mean_frontier"])
    # More test-time steps move meta-NML away from the MLE and towards the idealized NML.
    by_steps = [rows[f"meta-NML, {k} step{'s' if k > 1 else ''}"] for k in (1, 2, 5, 10)]
    to_mle = [float(r["abs_diff_to_mle"]) for r in by_steps]
    to_ideal = [float(r["abs_diff_to_idealized"]) for r in by_steps]
    assert to_mle == sorted(to_mle) and to_mle[-1] > to_mle[0]
    assert to_ideal[-1] < to_ideal[0]
    # The uncertainty bonus: meta-NML rewards the unvisited frontier above the visited states.
    assert float(by_steps[0]["mean_frontier"]) > float(by_steps[0]["mean_visited"])


def test_importance_weighting_fast_mode(tmp_path, reproduce_script):
    importance_weighting = reproduce_script("importance_weighting")
    summary = importance_weighting.main(["--fast", "--out", str(tmp_path)])
    assert (tmp_path / "importance_weighting_fig10.png").exists()
    rows = list(csv.DictReader(open(tmp_path / "importance_weighting.csv")))
    assert all(math.isfinite(float(r["query_loss"])) and math.isfinite(float(r["batch_loss"])) for r in rows)
    # Same objective, lower variance: the query loss (and the dataset loss) move smoothly with the weighting...
    assert summary["query_loss_roughness_with"] < 0.6 * summary["query_loss_roughness_without"]
    assert summary["batch_loss_roughness_with"] < summary["batch_loss_roughness_without"]
    # ...and both end near the same place.
    assert summary["final_batch_loss_with"] == pytest.approx(summary["final_batch_loss_without"], rel=0.3)


@pytest.mark.slow  # trains through the script
def test_runtime_tables_fast_mode(tmp_path, reproduce_script):
    runtime_tables = reproduce_script("runtime_tables")
    out = runtime_tables.main(["--fast", "--out", str(tmp_path)])
    assert (tmp_path / "runtime_tables.md").read_text().startswith("# Table 1 and Table 2")
    row = out["table2"][0]
    assert all(math.isfinite(v) and v > 0 for k, v in row.items() if k != "env")
    # Naive CNML is orders of magnitude slower per epoch than the feed-forward classifier and meta-NML.
    assert row["naive_cnml_extrapolated"] > 100 * max(row["vice"], row["mural_relabelled"])
    (r,) = out["per_input"].values()
    assert r["meta_fast_shared"] > r["feedforward"] and r["naive_cnml_extrapolated"] > 100 * r["meta_fast_shared"]


@pytest.mark.slow  # trains through the script
def test_hidden_rewards_fast_mode(tmp_path, reproduce_script):
    hidden_rewards = reproduce_script("hidden_rewards")
    rows = hidden_rewards.main(["--fast", "--out", str(tmp_path)])
    assert [r["method"] for r in rows] == ["MURAL", "VICE", "SAC-sparse"]
    for name in ("hidden_rewards_fig14.png", "hidden_rewards_fig18.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert len(list(csv.DictReader(open(tmp_path / "hidden_rewards.csv")))) == 3
    for r in rows:
        assert r["frames"] == 600 and r["hidden_reward_steps"] >= 0 and math.isfinite(r["env_return_last_fifth"])
        shares = [r[f"right_share_third{i}"] for i in (1, 2, 3)]
        assert all(0.0 <= s <= 1.0 for s in shares)
    # Resumable: a second call finds the finished runs and trains nothing.
    metrics = sorted((tmp_path / "runs_hidden_rewards").glob("*/metrics.jsonl"))
    stamps = [m.stat().st_mtime_ns for m in metrics]
    again = hidden_rewards.main(["--fast", "--out", str(tmp_path)])
    assert [m.stat().st_mtime_ns for m in metrics] == stamps and again == rows
    assert all(r["train_seconds"] > 0 for r in rows)
    # The same runs as committed copies (metrics and every 10th position, no checkpoint) give the same table where
    # it is read from the metrics, and pictures of their own.
    mr = sys.modules["method_runs"]
    committed = tmp_path / "committed"
    for folder in ("mural", "vice", "sac_sparse"):
        run, dest = tmp_path / "runs_hidden_rewards" / f"{folder}_seed0", committed / folder / "seed0"
        mr.save_visitation(run, dest)
        shutil.copy2(run / "metrics.jsonl", dest / "metrics.jsonl")
        positions, every = mr.run_positions(dest)
        kept = mr.subsample_indices(600, 10)
        assert every == 10 and torch.equal(positions, mr.buffer_positions(run)[kept].half().float())
    from_copies = hidden_rewards.main(["--committed", str(committed)])
    for key in ("method", "frames", "hidden_reward_steps", "env_return_last_fifth", "eval_env_return_last3"):
        assert [r[key] for r in from_copies] == [r[key] for r in rows], key
    for copy, full in zip(from_copies, rows):  # the subsample's shares estimate the buffer's (60 of 600 states)
        assert abs(copy["right_share_third1"] - full["right_share_third1"]) < 0.3
        assert copy["closest_to_hidden"] >= full["closest_to_hidden"]  # a subset gets no closer
    assert (committed / "hidden_rewards_fig18.png").stat().st_size > 10_000
    # Without the per-epoch hidden share, a subsample gives no count (an estimate would pass for one).
    assert hidden_rewards.hidden_reward_steps([{"frames": 1000}], positions, 10, None) is None
    with pytest.raises(SystemExit):  # --committed trains nothing, so it takes no training options
        hidden_rewards.main(["--committed", str(committed), "--fast"])


@pytest.mark.slow  # trains through the script
def test_shuffled_maze_fast_mode(tmp_path, reproduce_script):
    shuffled_maze = reproduce_script("shuffled_maze")
    rows = shuffled_maze.main(["--fast", "--out", str(tmp_path)])
    assert [r["method"] for r in rows] == ["MURAL", "VICE", "SAC-sparse"]
    assert (tmp_path / "shuffled_maze_fig16.png").stat().st_size > 10_000
    assert (tmp_path / "shuffled_maze_visitation.png").stat().st_size > 10_000
    for r in rows:
        assert r["frames"] == 600 and 0.0 <= r["best_eval_success"] <= 1.0
        assert r["best_final_distance"] <= r["last_final_distance"] and math.isfinite(r["best_final_distance"])
        assert 0.0 <= r["closest_in_training"] <= 16.5  # the start is 16.25 from the goal


@pytest.mark.slow  # trains through the script
def test_visitation_fast_mode(tmp_path, reproduce_script):
    visitation = reproduce_script("visitation")
    rows = visitation.main(["--fast", "--out", str(tmp_path)])
    assert [r["method"] for r in rows] == ["MURAL", "VICE"]
    for name in ("visitation_zigzag_maze_fig8.png", "visitation_zigzag_maze_fig15.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    for r in rows:
        assert r["frames"] == 600 and r["best_eval_distance"] <= r["last_eval_distance"]
        assert 0.0 <= r["closest_in_training"] <= 16.5 and 0.0 <= r["share_past_halfway"] <= 1.0


@pytest.mark.slow  # trains through the script
def test_reward_placement_fast_mode(tmp_path, reproduce_script):
    reward_placement = reproduce_script("reward_placement")
    rows = {r["placement"]: r for r in reward_placement.main(["--fast", "--out", str(tmp_path)])}
    assert set(rows) == {"collector", "refresh"} and (tmp_path / "reward_placement.png").stat().st_size > 10_000
    assert all(math.isfinite(r["stale_reward_gap"]) and r["total_s_per_epoch"] > 0 for r in rows.values())
    # Relabelling keeps the stored rewards those of the current classifier; collection-time rewards drift away.
    assert rows["refresh"]["stale_reward_gap"] < rows["collector"]["stale_reward_gap"]


@pytest.mark.slow  # trains through the script
def test_baselines_fast_mode_side_by_side_and_resumable(tmp_path, reproduce_script):
    baselines = reproduce_script("baselines")
    argv = [
        "--fast",
        "--methods",
        "MURAL",
        "SAC-sparse",
        "--zigzag-seeds",
        "0",
        "--spiral-seeds",
        "0",
        "--out",
        str(tmp_path),
    ]
    rows = baselines.main(argv)
    assert [(r["method"], r["env"]) for r in rows] == [
        ("MURAL", "zigzag_maze"),
        ("SAC-sparse", "zigzag_maze"),
        ("MURAL", "spiral_maze"),
        ("SAC-sparse", "spiral_maze"),
    ]
    assert (tmp_path / "baselines_curves.png").stat().st_size > 10_000
    for r in rows:
        assert r["frames"] == 600 and 0.0 <= r["best_eval_success"] <= 1.0 and r["train_seconds"] > 0
        assert r["best_final_distance"] <= r["last_final_distance"] and math.isfinite(r["closest_train_final_distance"])
    metrics = tmp_path / "runs_baselines" / "sac_sparse_spiral_maze_seed0" / "metrics.jsonl"
    stamp = metrics.stat().st_mtime_ns
    assert baselines.main(argv) == rows and metrics.stat().st_mtime_ns == stamp  # finished runs are not retrained
    with pytest.raises(SystemExit):
        baselines.main(["--fast", "--zigzag-seeds", "--spiral-seeds", "--out", str(tmp_path)])


@pytest.mark.slow  # trains through the script
def test_learner_gate_fast_mode_tabulates_the_oracle_runs(tmp_path, reproduce_script):
    gate = reproduce_script("learner_gate")
    argv = [
        "--fast",
        "--configs",
        "raw",
        "fourier32_s1",
        "--mazes",
        "zigzag_maze",
        "--seeds",
        "0",
        "--out",
        str(tmp_path),
    ]
    rows = gate.main(argv)
    assert [(r["config"], r["env"], r["seed"]) for r in rows] == [
        ("raw", "zigzag_maze", 0),
        ("fourier32_s1", "zigzag_maze", 0),
    ]
    for r in rows:
        assert r["frames"] == 600 and 0.0 <= r["last3_eval_success"] <= 1.0 and r["train_seconds"] > 0
        assert r["distance_at_10k"] is None  # the fast runs stop at 600 frames
    summary = list(csv.DictReader(open(tmp_path / "learner_gate_summary.csv")))
    assert [s["config"] for s in summary] == ["raw", "fourier32_s1"] and all(s["seeds"] == "1" for s in summary)
    assert (tmp_path / "learner_gate_curves.png").stat().st_size > 10_000
    # the oracle runs trained on the privileged reward, with the encoding only where asked
    import yaml

    overrides = yaml.safe_load(
        open(tmp_path / "runs_learner_gate" / "fourier32_s1_zigzag_maze_seed0" / ".hydra" / "overrides.yaml")
    )
    assert "baseline=oracle" in overrides and "network.encoding=fourier" in overrides
    with pytest.raises(SystemExit):
        gate.main(["--report-only", "--out", str(tmp_path / "empty")])


def test_first_success_and_distance_at_read_the_eval_rows(reproduce_script):
    gate = reproduce_script("learner_gate")
    rows = [
        {"frames": 1000, "eval/success_rate": 0.0, "eval/final_distance": 5.0},
        {"frames": 2000, "eval/success_rate": 0.67, "eval/final_distance": 1.0},
        {"frames": 3000, "eval/success_rate": 1.0, "eval/final_distance": 0.1},
    ]
    assert gate.first_success(rows) == 3000 and gate.first_success(rows, threshold=0.5) == 2000
    assert gate.distance_at(rows, 2000) == 1.0 and gate.distance_at(rows, 4000) is None


@pytest.mark.slow  # trains through the script
def test_cnml_fidelity_fast_mode_measures_snapshots_of_a_run(tmp_path, reproduce_script, monkeypatch):
    fidelity = reproduce_script("cnml_fidelity")
    rows = fidelity.main(["--fast", "--out", str(tmp_path), "--fresh-variants", "adaptation_mode=kernel"])
    names = ["online", "fresh", "fresh[adaptation_mode=kernel]", "tabular"]
    assert [(r["epoch"], r["classifier"]) for r in rows] == [(e, n) for e in (2, 4) for n in names]
    for r in rows:
        for key in ("p_goal", "p_frontier", "p_unvisited", "p_visited"):
            assert 0.0 < r[key] < 1.0, r
        assert -1.0 <= r["spearman"] <= 1.0 and r["visited_cells"] > 0
    for r in rows[3::4]:  # the exact-CNML reference: unvisited cells 1/2 (Theorem 1), ranks equal to its own
        assert r["p_frontier"] == r["p_unvisited"] == 0.5 and r["spearman"] == 1.0, r
        assert r["p_visited"] < 0.5 < r["p_goal"], r
        assert "frontier" not in r["fails"] and "spearman" not in r["fails"], r
    for r in rows:  # each row names the bars its own values miss
        assert r["fails"] == (" ".join(FidelityBars().failed(r)) or "none"), r
    assert rows[0]["states"] < rows[4]["states"]  # the later snapshot holds more of the run's replay
    # the snapshots outlive the checkpoint pruning (keep=2), and each has its picture
    kept = sorted(p.name for p in (tmp_path / "runs" / "seed0" / "checkpoint").glob("ckpt_*"))
    assert {"ckpt_000000002", "ckpt_000000004"} <= set(kept)
    for epoch in (2, 4):
        assert (tmp_path / f"fidelity_seed0_epoch{epoch:03d}.png").stat().st_size > 10_000
    assert (tmp_path / "classifier_over_runs.png").stat().st_size > 10_000
    assert len(list(csv.DictReader(open(tmp_path / "cnml_fidelity.csv")))) == 8
    # the shared-subset probe reads the same snapshots: one row per call, the subset's goal-example count bounded
    probe = reproduce_script("shared_draw_probe")
    calls = probe.main(["--run", str(tmp_path / "runs" / "seed0"), "--epoch", "4", "--calls", "8"])
    assert len(calls) == 8 and all(0 <= n <= 63 and 0.0 < low <= mean < 1.0 for n, mean, low in calls)
    # the reward probe reads them too: a maze's position has no named parts, so features are columns
    reward_probe = reproduce_script("reward_probe")
    run, out = tmp_path / "runs" / "seed0", tmp_path / "probe.csv"
    argv = ["--run", str(run), "--sample", "64", "--top", "16", "--widest", "0", "--set", "0=-1,2"]
    rows = reward_probe.main([*argv, "--shift", "1=0,0.5", "--fresh", "fourier.sigma=2.0", "--out", str(out)])
    labels = ["visited", "widest 0", "0 = -1", "0 = 2", "1 + 0", "1 + 0.5", "success examples"]
    classifiers = ["online", "fresh", "fresh[fourier.sigma=2.0]"]  # the latest snapshot (epoch 4), then two new fits
    assert [(r["classifier"], r["states"]) for r in rows] == [(c, label) for c in classifiers for label in labels]
    assert [r["count"] for r in rows[:7]] == [64, 16, 16, 16, 64, 64, 150]
    assert all(0.0 < r["median_p"] <= r["max_p"] <= 1.0 for r in rows), rows
    for block in (rows[:7], rows[7:14], rows[14:]):  # a zero shift holds the sample's states: its row, to the bit
        assert [block[4][k] for k in ("median_p", "max_p")] == [block[0][k] for k in ("median_p", "max_p")]
        assert block[5]["median_p"] != block[0]["median_p"]
    assert rows[7]["median_p"] != rows[0]["median_p"]  # a new fit is not the run's classifier
    _, _, visited = reward_probe.load_snapshot(run, 4)
    frontier = visited[:, 0].sort(descending=True).values  # the widest set: the 16 largest x of the buffer
    assert (rows[1]["feature_min"], rows[1]["feature_max"]) == (float(frontier[15]), float(frontier[0]))
    assert all(r["feature_min"] is None for r in rows if r["states"] != "widest 0")
    assert len(list(csv.DictReader(open(out)))) == len(rows)
    with pytest.raises(ValueError, match="--set: feature 'door_angle' is neither a component name .none"):
        reward_probe.main(["--run", str(run), "--set", "door_angle=0.5"])
    with pytest.raises(ValueError, match="--shift: expected FEATURE=v1,v2"):
        reward_probe.main(["--run", str(run), "--shift", "1"])
    with pytest.raises(ValueError, match="a fresh variant is key=value"):
        reward_probe.main(["--run", str(run), "--fresh", "fourier.sigma"])
    visits_csv = tmp_path / "visits.csv"  # the buffer over the run, in blocks of 1000 env steps
    reward_probe.main(
        ["--run", str(run), "--sample", "8", "--visits", "0=0", "--block", "1000", "--visits-out", str(visits_csv)]
    )
    blocks = list(csv.DictReader(open(visits_csv)))
    assert sum(int(b["count"]) for b in blocks) == len(visited) and len(blocks) == -(-len(visited) // 1000)
    assert all(float(b["< 0"]) + float(b[">= 0"]) == pytest.approx(1.0) for b in blocks)
    loaded = reward_probe.load_snapshot(run, 4)  # the same snapshot without its classifier, as an oracle run's
    monkeypatch.setattr(reward_probe, "load_snapshot", lambda *_: ({**loaded[0], "classifier": None}, *loaded[1:]))
    with pytest.raises(ValueError, match="holds no success classifier .* or ask for --visits alone"):
        reward_probe.main(["--run", str(run)])
    assert reward_probe.main(["--run", str(run), "--visits", "0=0", "--visits-out", str(visits_csv)]) == []
    assert sum(int(b["count"]) for b in csv.DictReader(open(visits_csv))) == len(visited)


def test_reward_probe_visits_share_each_block_of_stored_states_among_the_bands(reproduce_script):
    reward_probe = reproduce_script("reward_probe")
    values = torch.tensor([0.0, 0.3, 0.5, 0.8, 0.9, 0.2, 0.29, 0.31])
    rows = reward_probe.visits(values, [0.3, 0.8], 3)
    labels = ["< 0.3", "[0.3, 0.8)", ">= 0.8"]  # an edge value falls in the band it opens
    assert [[r[label] for label in labels] for r in rows] == [[1 / 3, 2 / 3, 0.0], [1 / 3, 0.0, 2 / 3], [0.5, 0.5, 0.0]]
    assert [(r["steps_from"], r["steps_to"], r["count"]) for r in rows] == [(0, 3, 3), (3, 6, 3), (6, 8, 2)]
    assert [r["feature_max"] for r in rows] == pytest.approx([0.5, 0.9, 0.31])
    with pytest.raises(ValueError, match="the edges must increase strictly"):
        reward_probe.visits(values, [0.8, 0.3], 3)
    with pytest.raises(ValueError, match="--block must be a positive"):
        reward_probe.visits(values, [0.3], 0)
    args = argparse.Namespace(visits="0:2=0.5", block=3, visits_out=None)
    with pytest.raises(ValueError, match="--visits: feature '0:2' has 2 columns; give one column"):
        reward_probe.visit_rows(values.reshape(4, 2), {"frames": 4}, args, {})
    args.visits = "1=0.5"
    with pytest.raises(ValueError, match="it has wrapped"):
        reward_probe.visit_rows(values.reshape(4, 2), {"frames": 9}, args, {})
    assert [r["count"] for r in reward_probe.visit_rows(values.reshape(4, 2), {"frames": 4}, args, {})] == [3, 1]


def test_reward_probe_names_the_door_observation_components_by_their_columns(reproduce_script):
    from hydra import compose, initialize_config_dir

    from torchrl_mural.builders import make_env, make_task, resolve_config

    reward_probe = reproduce_script("reward_probe")
    with initialize_config_dir(config_dir=str(reward_probe.mr.REPO / "conf"), version_base="1.3"):
        cfg = resolve_config(compose("config", overrides=["env=sawyer_door", "preset=smoke"]))
    task = make_task(cfg)
    env = make_env(cfg, batch_size=1, seed=0, task=task)
    names = reward_probe.feature_slices(cfg, task, env)
    assert names == {"hand_pos": slice(0, 3), "door_angle": slice(3, 4)}
    td = env.reset()
    for name, columns in names.items():  # each name's columns of the classifier input hold that component
        torch.testing.assert_close(td["observation"][..., columns], td[name].to(torch.float32))
    assert reward_probe.parse_feature("door_angle", names, 4, argument="--widest") == slice(3, 4)
    assert reward_probe.parse_feature("0:3", names, 4, argument="--widest") == slice(0, 3)
    with pytest.raises(ValueError, match="--widest: feature 'puck_xy' is neither a component name .hand_pos, door"):
        reward_probe.parse_feature("puck_xy", names, 4, argument="--widest")
    with pytest.raises(ValueError, match="within the classifier input's 4 columns"):
        reward_probe.parse_feature("2:5", names, 4, argument="--widest")
    env.close()


@pytest.mark.slow  # trains through the script
def test_classifier_search_fast_mode_tabulates_each_candidate(tmp_path, reproduce_script):
    search = reproduce_script("classifier_search")
    summary = search.main(["--fast", "--out", str(tmp_path)])
    assert [s["candidate"] for s in summary] == ["authors_maze_values", "inner0.1_both_fourier_pool4k (ours)"]
    rows = list(csv.DictReader(open(tmp_path / "classifier_search.csv")))
    assert [r["epoch"] for r in rows] == ["0.0", "2.0", "4.0"] * 2
    assert all(0 < float(r["p_goal"]) < 1 and -1 <= float(r["spearman"]) <= 1 for r in rows)
    assert float(rows[2]["states"]) > float(rows[0]["states"])  # the replay grows along the maze
    assert (tmp_path / "classifier_search.png").stat().st_size > 10_000
    # the authors' maze values really reach the classifier (raw inputs), ours the Fourier encoding
    cfg = search.classifier_config(search.CANDIDATES["authors_maze_values"], fast=True)
    assert cfg.classifier.encoding == "none" and cfg.classifier.queries_from == "negatives"


def test_headline_collects_runs_and_measures_success_on_the_last_three_evaluations(tmp_path, reproduce_script):
    import json

    headline = reproduce_script("headline")
    run = tmp_path / "runs" / "zigzag_maze" / "mural" / "seed0"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    (run / "pictures").mkdir()
    for epoch in (5, 10):
        (run / "pictures" / f"epoch_{epoch:04d}.png").write_bytes(b"png")
    success = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0]
    rows = [
        {
            "frames": 1000 * (i + 1),
            "epoch": i + 1,
            "train/success_rate": 0.0,
            "time/sac_update": 1.0,
            "eval/success_rate": s,
            "eval/final_distance": 1.0 - s,
        }
        for i, s in enumerate(success)
    ]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "out"
    table = headline.main(["--runs", str(tmp_path / "runs"), "--out", str(out)])
    copied = out / "zigzag_maze" / "mural" / "seed0"
    assert (copied / "metrics.jsonl").exists() and (copied / ".hydra" / "overrides.yaml").exists()
    assert [p.name for p in copied.glob("*.png")] == ["epoch_0010.png"]  # the last evaluation's picture only
    (row,) = table
    assert row["success_last3"] == pytest.approx(2 / 3, abs=1e-3) and row["first_success_frames"] == 3000
    assert row["frames"] == 6000 and row["best_final_distance"] == 0.0
    # the first evaluation at the bar is epoch 3 (3 s of timers), the first three in a row never come
    assert (row["bar_frames"], row["bar_minutes"]) == (3000, 0.1) and row["bar3_frames"] is None
    assert headline.time_to_bar(rows + [dict(rows[-1], frames=7000)], in_a_row=3) == (7000, 0.1)
    assert (out / "headline.csv").exists() and (out / "headline_curves.png").stat().st_size > 10_000
    assert (out / "headline_main.png").stat().st_size > 10_000  # `mural` is one of the main methods' folders
    assert headline.plot(out, ("mural",), "mural_only.png").stat().st_size > 10_000
    assert headline.plot(out, ("vice",), "vice_only.png") is None
    assert headline.main(["--report-only", "--out", str(out)]) == table
    assert headline.collect(tmp_path / "runs", out) == [copied]  # the same run again (e.g. resumed since): updated
    (run / ".hydra" / "overrides.yaml").write_text("- seed=0\n- optim.utd_ratio=0.5\n")
    with pytest.raises(ValueError, match="holds another run than"):  # never over a committed run of other settings
        headline.collect(tmp_path / "runs", out)


def test_robot_collects_task_runs_with_their_own_curves(tmp_path, reproduce_script):
    import json

    robot = reproduce_script("robot")
    for method, successes in (("oracle", [0.0, 1.0, 1.0, 1.0]), ("mural", [0.0, 0.0, 0.33, 1.0])):
        run = tmp_path / "runs" / "sawyer_push" / method / "seed0"
        (run / ".hydra").mkdir(parents=True)
        (run / ".hydra" / "overrides.yaml").write_text(f"- env=sawyer_push\n- baseline={method}\n")
        rows = [
            {"frames": 5000 * (i + 1), "epoch": 5 * (i + 1), "time/sac_update": 30.0, "train/success_rate": 0.0}
            | {"eval/success_rate": s, "eval/final_distance": 0.15 * (1 - s)}
            for i, s in enumerate(successes)
        ]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "out"
    table = robot.main(["--runs", str(tmp_path / "runs"), "--out", str(out)])
    by_method = {r["method"]: r for r in table}
    assert set(by_method) == {"oracle", "mural"} and all(r["env"] == "sawyer_push" for r in table)
    # the oracle is at the bar from its second evaluation (10k, after 1 minute of timers) and stays there
    assert (by_method["oracle"]["bar_frames"], by_method["oracle"]["bar_minutes"]) == (10_000, 1.0)
    assert by_method["oracle"]["bar3_frames"] == 20_000 and by_method["mural"]["bar3_frames"] is None
    assert by_method["mural"]["success_last3"] == pytest.approx(0.443, abs=1e-3)
    for method in ("oracle", "mural"):
        copied = out / "sawyer_push" / method / "seed0"
        assert (copied / ".hydra" / "overrides.yaml").exists() and (copied / "curves.png").stat().st_size > 5_000
    assert (out / "robot.csv").exists() and (out / "robot_curves.png").stat().st_size > 10_000
    assert robot.main(["--report-only", "--out", str(out)]) == table
    assert robot.main(["--check-rows", "2", "--only", "ant_maze/*", "--out", str(out)]) == []  # no match: no re-run


def test_exploration_collects_runs_and_draws_each_claim_from_the_copies(tmp_path, reproduce_script):
    import json

    exploration = reproduce_script("exploration")
    runs, out = tmp_path / "runs", tmp_path / "out"

    def evaluation(i: int, hidden: float) -> dict:
        return {"eval/success_rate": 0.0, "eval/final_distance": 4.0, "eval/env_return": 5 * i * hidden}

    for env in ("double_sided_maze", "shuffled_zigzag_maze"):
        for method, hidden in (("mural", 0.1), ("vice", 0.0), ("sac_sparse", 0.0)):
            run = runs / env / method / "seed0"
            (run / ".hydra").mkdir(parents=True)
            (run / ".hydra" / "overrides.yaml").write_text(f"- env={env}\n- baseline={method}\n")
            rows = [
                {"frames": 1000 * (i + 1), "epoch": i + 1, "time/sac_update": 6.0, "train/success_rate": 0.0}
                | {"train/env_return": 10 * hidden, "train/hidden_share": hidden}
                | (evaluation(i, hidden) if i % 2 else {})
                for i in range(6)
            ]
            (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    copied = exploration.collect(runs, out)  # no checkpoints here: the copies get no visitation
    assert len(copied) == 6 and not any((c / "visitation.pt").exists() for c in copied)
    for dest in copied:  # what save_visitation writes: every 10th position, right of the start for MURAL only
        x = 3.0 if dest.parent.name == "mural" else -3.0
        torch.save({"every": 10, "positions": torch.tensor([[x, 0.0]] * 600).half()}, dest / "visitation.pt")
    table = exploration.main(["--report-only", "--out", str(out)])
    assert {(r["env"], r["method"]) for r in table} == {
        (e, m) for e in ("double_sided_maze", "shuffled_zigzag_maze") for m in ("mural", "vice", "sac_sparse")
    }
    assert (out / "exploration.csv").exists()
    hidden = {r["method"]: r for r in csv.DictReader(open(out / "double_sided_maze" / "hidden_rewards.csv"))}
    assert hidden["MURAL"]["hidden_reward_steps"] == "600" and hidden["VICE"]["hidden_reward_steps"] == "0"
    assert float(hidden["MURAL"]["eval_env_return_last3"]) == pytest.approx(1.5)  # evals at i = 1, 3, 5: 0.5, 1.5, 2.5
    assert hidden["MURAL"]["right_share_third3"] == "1.0" and hidden["VICE"]["right_share_third1"] == "0.0"
    for name in ("double_sided_maze/hidden_rewards_fig14.png", "shuffled_zigzag_maze/shuffled_maze_fig16.png"):
        assert (out / name).stat().st_size > 10_000, name
    with pytest.raises(FileNotFoundError, match="no committed runs with an evaluation under"):
        reproduce_script("hidden_rewards").main(["--committed", str(tmp_path / "nothing")])
    (out / "double_sided_maze" / "vice" / "seed0" / "visitation.pt").unlink()
    with pytest.raises(FileNotFoundError, match="has neither visitation.pt nor a checkpoint"):
        exploration.main(["--report-only", "--out", str(out)])


def test_visitation_subsample_takes_every_step_of_an_episode_alike(reproduce_script):
    mr = reproduce_script("method_runs")
    kept = mr.subsample_indices(100_000, 10)  # 100 epochs of 10 envs x 100 steps, stored env by env
    assert len(kept) == 10_000 and bool((kept.diff() > 0).all())  # distinct, in collection order
    per_step = torch.bincount(kept % 100, minlength=100)  # how often each step of an episode is kept
    assert per_step.min() > 60 and per_step.max() < 140  # ~100 each (a stride of 10 keeps 10 steps 1000 times)
    assert torch.equal(kept, mr.subsample_indices(100_000, 10))  # seeded


def test_headline_same_budget_judges_each_run_on_its_evaluations_up_to_the_budget(tmp_path, reproduce_script):
    import json

    headline = reproduce_script("headline")
    success = {"mural": [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0], "vice": [0.0, 0.0, 0.0, 0.0]}
    for method, curve in success.items():
        run = tmp_path / "zigzag_maze" / method / "seed0"
        run.mkdir(parents=True)
        rows = [
            {
                "frames": 1000 * (i + 1),
                "epoch": i + 1,
                "train/success_rate": 0.0,
                "time/sac_update": 1.0,
                "eval/success_rate": s,
                "eval/final_distance": 1.0 - s,
            }
            for i, s in enumerate(curve)
        ]
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    table = headline.table(tmp_path)
    # at 5k the last three evaluations are 1, 0, 1: below the bar although the run ends at 1.0 (8k)
    mural, vice = headline.same_budget(table, tmp_path, {"zigzag_maze": 5000})
    assert (mural["method"], mural["seeds"], mural["seeds_at_bar"]) == ("mural", 1, 0)
    assert mural["success_last3_per_seed"] == "0.67" and mural["first_success_per_seed"] == "3k"
    assert mural["short_seeds"] == "" and vice["short_seeds"] == "0 (4k)" and vice["first_success_per_seed"] == "-"
    assert mural["closest_distance_per_seed"] == "0.00" and vice["closest_distance_per_seed"] == "1.00"
    # several budgets per maze: one row per budget, in the order given
    early, late = headline.same_budget(table, tmp_path, {"zigzag_maze": (2000, 8000)}, methods=("mural",))
    assert (early["budget_frames"], early["seeds_at_bar"], early["first_success_per_seed"]) == (2000, 0, "-")
    assert early["closest_distance_per_seed"] == "1.00" and late["seeds_at_bar"] == 1
    (mural,) = headline.same_budget(table, tmp_path, {"zigzag_maze": 8000}, methods=("mural",))
    assert mural["seeds_at_bar"] == 1 and mural["success_last3_per_seed"] == "1.00"
    assert headline.same_budget(table, tmp_path, {"spiral_maze": 8000}) == []  # no run of that maze


@pytest.mark.slow  # trains through the script
def test_headline_check_rows_replays_a_committed_run_and_names_the_first_difference(tmp_path, reproduce_script):
    import json

    headline = reproduce_script("headline")
    mr = reproduce_script("method_runs")
    out = tmp_path / "out"
    run = out / "zigzag_maze" / "mural" / "seed3"
    # a "committed" run of 3 smoke epochs; the check re-runs its first 2 from its own .hydra/overrides.yaml
    mr.run_method(run, ["preset=smoke", "seed=3", "num_threads=1"], 600)
    (result,) = headline.check_rows(out, 2, work=tmp_path)
    assert result["identical"] and result["max_relative_difference"] == 0.0 and result["first_difference"] == ""
    # the host names torch's kernel set too: two hosts of one model name may replay differently (AVX2 vs AVX-512)
    assert result["host"].endswith(f", {torch.backends.cpu.get_cpu_capability()} kernels")
    assert (out / "reproducibility.csv").exists()
    assert headline.check_rows(out, 2, only="spiral_maze/*") == []  # --only: nothing matches, nothing re-run
    with open(out / "reproducibility.csv", "a") as f:  # a row of a run not re-run below, in an older layout
        f.write("zigzag_maze/vice/seed0,2,True,0.0,,AMD\n")
    rows = mr.read_metrics(run)
    rows[0]["time/sac_update"] += 5.0  # timers are not compared
    del rows[0]["sac/entropy"]  # a metric the script logs since the run: listed, not a difference
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (result,) = headline.check_rows(out, 2, work=tmp_path)
    assert result["identical"] and result["metrics_only_in_replay"] == "sac/entropy"
    rows[1]["sac/loss_qvalue"] *= 1.001  # a metric that drifted
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (result,) = headline.check_rows(out, 2, work=tmp_path)
    assert not result["identical"] and result["first_difference"].startswith("epoch 2: sac/loss_qvalue")
    kept = list(csv.DictReader(open(out / "reproducibility.csv")))
    assert [r["run"] for r in kept] == ["zigzag_maze/mural/seed3", "zigzag_maze/vice/seed0"]
    assert kept[0]["identical"] == "False" and kept[1]["identical"] == "True"
    assert result["max_relative_difference"] == pytest.approx(0.001, rel=0.01)
    with pytest.raises(ValueError, match="epochs must be an int >= 1"):
        headline.check_rows(out, 0)


def test_replay_pins_the_values_a_changed_default_would_set_otherwise(tmp_path, reproduce_script):
    import yaml

    headline = reproduce_script("headline")
    run = tmp_path / "zigzag_maze" / "mural" / "seed3"
    (run / ".hydra").mkdir(parents=True)
    overrides = ["preset=smoke", "seed=3", "num_threads=1", "resume=true"]
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    config = headline._compose(overrides[:2])
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    assert headline.replay_overrides(run) == ["preset=smoke", "seed=3"]  # nothing changed since the run
    # the run recorded values that today's defaults no longer give: each is pinned, in Hydra's grammar
    config["classifier"]["k_query"], config["classifier"]["adaptation_mode"] = 2.5, "per_query"
    config["classifier"]["hidden_sizes"], config["gone_since"] = [8, 8], 1
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    pins = headline.replay_overrides(run)[2:]
    assert sorted(pins) == [
        "classifier.adaptation_mode='per_query'",
        "classifier.hidden_sizes=[8,8]",
        "classifier.k_query=2.5",
    ]
    replayed = headline._compose(headline.replay_overrides(run))
    assert replayed["classifier"]["hidden_sizes"] == [8, 8] and replayed["classifier"]["adaptation_mode"] == "per_query"
    # a run from before a key existed replays as it ran then, not at the key's later default
    for key in ("adaptation_mode", "k_query", "hidden_sizes"):
        config["classifier"].pop(key)
    config["env"].pop("goal_example_radius"), config["baseline"].pop("reward_cache")
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    pins = headline.replay_overrides(run)[2:]
    assert sorted(pins) == [
        "baseline.reward_cache=null",
        "classifier.adaptation_mode='shared'",
        "env.goal_example_radius=null",
    ]


def test_replay_of_an_ant_run_from_before_the_gear_option_pins_gymnasiums_gear(tmp_path, reproduce_script):
    import yaml

    headline = reproduce_script("headline")
    run = tmp_path / "ant_maze" / "oracle" / "seed0"
    (run / ".hydra").mkdir(parents=True)
    overrides = ["env=ant_maze", "baseline=oracle", "seed=0"]
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    config = headline._compose(overrides)
    assert config["env"]["task_options"] == {"actuator_gear": 30.0}  # today's ant: the authors' gear
    config["env"].pop("task_options")
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    assert headline.replay_overrides(run) == overrides + ["env.task_options.actuator_gear=150.0"]
    assert headline._compose(headline.replay_overrides(run))["env"]["task_options"]["actuator_gear"] == 150.0


@pytest.mark.slow  # trains through the script
def test_bench_epoch_quick_mode_times_each_phase(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_epoch.py"
    out = subprocess.run(
        [sys.executable, str(bench), "--quick", "--sizes", "2000", "--schemes", "grid", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    last = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(last) >= {"mural_epoch_s", "vice_epoch_s", "sac_step_ms", "lean_sac_step_ms", "plain_sac_step_ms"}
    assert last["mural_epoch_s"]["2000"] > 0 and last["plain_sac_step_ms"] > 0
    rows = json.loads((tmp_path / "bench_epoch_quick.json").read_text())["epochs"]
    grid = next(r for r in rows if r["scheme"] == "grid")
    assert 0 <= grid["grid_error"] < 0.2 and grid["exact_noise"] >= 0  # a cached reward close to the exact one
    assert (tmp_path / "bench_epoch_quick.md").read_text().startswith("# Epoch cost")


@pytest.mark.slow  # trains through the script
def test_bench_bf16_quick_mode_compares_precisions(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_bf16.py"
    out = subprocess.run(
        [sys.executable, str(bench), "--quick", "--out", str(tmp_path)], capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rows = json.loads((tmp_path / "bench_bf16_quick.json").read_text())["rows"]
    assert {r["part"] for r in rows} == {"meta-NML labelling (256 states)", "SAC step (batch 256)"}
    labelling = next(r for r in rows if r["max_abs_dp"] is not None)
    assert labelling["max_abs_dp"] > 0 and labelling["fp32_noise_max"] > 0  # same seed: only the precision differs
    assert labelling["mean_abs_dp"] <= labelling["max_abs_dp"] < 1
    assert all(r["fp32_ms"] > 0 and r["bf16_ms"] > 0 for r in rows)
    assert "Adoption rule" in (tmp_path / "bench_bf16_quick.md").read_text()


def test_time_to_goal_rescales_each_run_to_the_same_host_epoch_cost(tmp_path, reproduce_script):
    import json

    time_to_goal = reproduce_script("time_to_goal")

    def write(run, epoch_seconds, bar_epoch=None, epochs=60, first_epoch_seconds=None):
        run.mkdir(parents=True)
        rows = []
        for i in range(epochs):
            row = {"frames": 1000 * (i + 1), "time/sac_update": epoch_seconds, "time/fps": 1.0}
            if i == 0 and first_epoch_seconds is not None:
                row["time/sac_update"] = first_epoch_seconds  # outside the epochs 11-50 window
            if bar_epoch is not None:
                row["eval/success_rate"] = 1.0 if i + 1 >= bar_epoch else 0.0
            rows.append(row)
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))

    same_host, headline = tmp_path / "same_host", tmp_path / "headline"
    write(same_host / "current_default" / "seed0", 2.0, first_epoch_seconds=100.0)
    write(same_host / "previous_default" / "seed0", 4.0, first_epoch_seconds=100.0)
    write(headline / "mural" / "seed0", 4.0, bar_epoch=30)  # 2 own minutes to the bar, host 2x faster: 1 minute
    write(headline / "mural_region_kernel" / "seed0", 8.0, bar_epoch=45)  # 6 own minutes, 3 at the host's cost
    result = time_to_goal.main(
        ["--headline", str(headline), "--same-host", str(same_host), "--out", str(tmp_path / "t.csv")]
    )
    rows = time_to_goal.rescaled_runs(headline, same_host)
    new, old = rows
    assert (new["bar_frames"], new["bar_own_minutes"], new["bar_host_minutes"]) == (30000, 2.0, 1.0)
    assert (new["bar3_frames"], new["bar3_host_minutes"]) == (32000, 1.1)
    assert (old["bar_frames"], old["bar_own_minutes"], old["bar_host_minutes"]) == (45000, 6.0, 3.0)
    assert (new["host_epoch_seconds"], old["own_epoch_seconds"]) == (2.0, 8.0)
    assert result["minutes_ratio"] == 0.333 and result["epoch_ratio"] == 0.5
    assert result["frames_ratio"] == 0.667 and result["product_ratio"] == 0.333
    assert (tmp_path / "t.csv").read_text().startswith("default,folder,seed,bar_frames")

    write(headline / "mural" / "seed1", 4.0)  # never at the bar
    with pytest.raises(ValueError, match=r"seeds \[1\] never reach the bar"):
        time_to_goal.summary(time_to_goal.rescaled_runs(headline, same_host))
    short = tmp_path / "short"
    write(short / "current_default" / "seed0", 2.0, epochs=40)
    with pytest.raises(ValueError, match=r"epochs=\(10, 50\) needs at least 50 logged epochs; the run has 40"):
        time_to_goal.rescaled_runs(headline, short)
