"""rl.plot: the convergence curves' numbers by hand (mean and band over seeds, the trailing mean), the figure
written atomically by the CLI, and bad inputs refused with exit 2."""

import csv
import dataclasses

import numpy as np
import pytest

from rl import plot
from rl.config import Algo, TrainConfig
from rl.trainer import METRIC_COLUMNS


def fake_run(folder, seed, values, base=None, **changes):
    """A run folder with the config base (default: TrainConfig's defaults for 4 episodes of 2 worlds) with seed
    and changes, and a metrics.csv whose PANELS columns hold values, in episode order; the other columns 0."""
    folder.mkdir(parents=True)
    base = base or dataclasses.replace(TrainConfig(), episodes=4, n_envs=2)
    config = dataclasses.replace(base, seed=seed, **changes)
    (folder / "config.json").write_text(config.to_json())
    with (folder / "metrics.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=METRIC_COLUMNS)
        writer.writeheader()
        for i, value in enumerate(values):
            row = dict.fromkeys(METRIC_COLUMNS, 0.0)
            row.update({key: value for key in plot.PANELS}, episode=i + 1)
            writer.writerow(row)
    return folder


def test_trailing_mean_by_hand():
    assert np.allclose(plot.trailing_mean(np.array([1.0, 2.0, 3.0, 4.0]), 2), [1.0, 1.5, 2.5, 3.5])
    assert np.allclose(plot.trailing_mean(np.array([1.0, 2.0, 3.0, 4.0]), 3), [1.0, 1.5, 2.0, 3.0])
    assert np.allclose(plot.trailing_mean(np.array([5.0, 7.0]), 1), [5.0, 7.0])
    with pytest.raises(ValueError, match="window"):
        plot.trailing_mean(np.array([1.0]), 0)


def test_a_group_is_the_mean_and_std_over_its_seeds_as_far_as_its_shortest_run(tmp_path):
    runs = [
        plot.read_run(fake_run(tmp_path / "s0", 0, [1.0, 2.0, 3.0, 4.0])),
        plot.read_run(fake_run(tmp_path / "s1", 1, [3.0, 4.0, 5.0])),  # still training: one episode less
        plot.read_run(fake_run(tmp_path / "mappo", 0, [7.0, 7.0], algo=Algo.MAPPO)),
    ]
    first, second = plot.group_curves(runs)
    assert first.name == "bmappo/ideal" and second.name == "mappo/ideal"
    assert list(first.episode) == [1, 2, 3]
    for key in plot.PANELS:
        assert np.allclose(first.mean[key], [2.0, 3.0, 4.0]) and np.allclose(first.std[key], [1.0, 1.0, 1.0])
    assert np.allclose(second.mean["ue_reward"], [7.0, 7.0]) and np.allclose(second.std["ue_reward"], 0.0)
    smoothed = plot.group_curves(runs[:2], smooth=2)[0]
    assert np.allclose(smoothed.mean["uav_reward"], [2.0, 2.5, 3.5])  # (1, 1.5, 2.5) and (3, 3.5, 4.5)


def test_runs_that_differ_in_more_than_the_seed_are_refused(tmp_path):
    runs = [
        plot.read_run(fake_run(tmp_path / "a", 0, [1.0, 2.0])),
        plot.read_run(fake_run(tmp_path / "b", 1, [1.0, 2.0], eval_episodes=3)),
    ]
    with pytest.raises(ValueError, match="differ in more than the seed"):
        plot.group_curves(runs)


def test_the_cli_draws_a_png_atomically_from_a_real_run(tiny_run, tmp_path, run_main):
    out = tmp_path / "figs" / "curves.png"
    seed1 = fake_run(tmp_path / "s1", 1, [1.0, 2.0, 3.0, 4.0], base=TrainConfig.from_file(tiny_run / "config.json"))
    done = run_main(plot.main, tiny_run, seed1, "--out", out)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert [p.name for p in out.parent.iterdir()] == ["curves.png"]  # no temporary file left
    assert done.stdout.splitlines()[1].startswith("  bmappo/ideal: 2 run(s), episodes 1..4, last ue_reward ")
    svg = tmp_path / "curves.svg"
    assert run_main(plot.main, tiny_run, "--out", svg, "--smooth", "2", "--title", "tiny").returncode == 0
    assert "<svg" in svg.read_text()[:500]


def test_bad_inputs_exit_2_with_the_file_named(tiny_run, tmp_path, run_main):
    done = run_main(plot.main, tiny_run, "--out", tmp_path / "curves.csv")
    assert done.returncode == 2 and "the suffix picks the figure's format: .png, .pdf or .svg" in done.stderr
    done = run_main(plot.main, tmp_path, "--out", tmp_path / "c.png")
    assert done.returncode == 2 and f"{tmp_path}: not a run folder" in done.stderr
    broken = fake_run(tmp_path / "broken", 0, [1.0])
    (broken / "metrics.csv").write_text("episode,ue_reward\n1,0.5\n")
    done = run_main(plot.main, broken, "--out", tmp_path / "c.png")
    assert done.returncode == 2 and "no column uav_reward, weighted_energy_j, deadline_met_wc" in done.stderr
    assert run_main(plot.main, tiny_run, "--out", tmp_path / "c.png", "--smooth", "0").returncode == 2
    assert not (tmp_path / "c.png").exists()
