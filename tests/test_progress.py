"""mec.progress: a bar on a terminal, plain lines at an interval elsewhere (never a carriage return in a log), and
the progress and start lines of the long-running CLIs."""

import io

import pytest

from mec.progress import DEFAULT_LOG_EVERY_S, Progress
from rl import evaluate


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_one_plain_line_per_interval_and_one_at_the_end():
    stream, clock = io.StringIO(), Clock()
    with Progress(10, unit="episodes", desc="train", stream=stream, clock=clock) as progress:
        for _ in range(4):
            clock.now += DEFAULT_LOG_EVERY_S / 2
            progress.update(1, ue_r="-2.1")
    lines = stream.getvalue().splitlines()
    # after 2 episodes (10 s: the interval), after 4 (20 s); and at the end, nothing new: no third line
    assert lines == [
        "train: 2/10 episodes (20 %), 10 s, ~40 s left; ue_r -2.1",
        "train: 4/10 episodes (40 %), 20 s, ~30 s left; ue_r -2.1",
    ]
    assert "\r" not in stream.getvalue()


def test_the_last_line_comes_at_close_and_a_resumed_count_starts_where_it_was():
    stream, clock = io.StringIO(), Clock()
    progress = Progress(8, unit="episodes", desc="train", stream=stream, clock=clock, initial=4, log_every_s=60)
    clock.now += 30
    progress.update(2)
    progress.close()
    progress.close()  # once only
    assert stream.getvalue() == "train: 6/8 episodes (75 %), 30 s, ~30 s left\n"


def test_a_terminal_gets_a_bar_unless_an_interval_is_asked_for():
    bar = Terminal()
    with Progress(3, unit="slots", desc="evaluate", stream=bar) as progress:
        progress.update(3)
    assert "\r" in bar.getvalue() and "3/3" in bar.getvalue()
    lines, clock = Terminal(), Clock()
    with Progress(3, unit="slots", desc="evaluate", stream=lines, log_every_s=1, clock=clock) as progress:
        clock.now += 1
        progress.update(1)
    assert lines.getvalue() == "evaluate: 1/3 slots (33 %), 1 s, ~2 s left\n"


def test_disabled_progress_prints_nothing_and_bad_intervals_are_refused():
    stream = io.StringIO()
    with Progress(3, unit="slots", desc="x", stream=stream, enabled=False, log_every_s=1e-9) as progress:
        progress.update(3)
    assert stream.getvalue() == ""
    with pytest.raises(ValueError, match="log_every_s"):
        Progress(3, unit="slots", desc="x", log_every_s=0)


def test_a_long_cli_says_where_its_output_goes_and_shows_progress_on_stderr(run_main):
    scenario = ["--ues", "3", "--uavs", "2", "--set", "env.params.scenario.num_slots=5"]
    args = ["--policy", "heuristic", *scenario, "--episodes", "2", "--log-every", "1e-9"]
    done = run_main(evaluate.main, *args, "--no-score")
    assert done.returncode == 0
    err = done.stderr.splitlines()
    assert err[0].startswith("python -m rl.evaluate: evaluating the heuristic policy on 2 episodes (")
    assert err[0].endswith("the figures go to stdout")
    assert [line.split(" (")[0] for line in err[1:]] == [f"evaluate: {n}/5 slots" for n in range(1, 6)]
    assert "weighted_energy_j" in done.stdout and "slots" not in done.stdout
    # The score's references say what they compute, and count its world-slots: the random policy's 2 x 5 at
    # once, then the best responses' 2 x 5 slot by slot (2 worlds in each).
    done = run_main(evaluate.main, *args)
    err = done.stderr.splitlines()[6:]
    assert err[0].startswith("python -m rl.evaluate: computing the score's references on the same 2 worlds")
    want = [f"references: {n}/20 world-slots" for n in (10, 12, 14, 16, 18, 20)]
    assert [line.split(" (")[0] for line in err[1:]] == want
    assert "ue_score" in done.stdout
    assert run_main(evaluate.main, "--policy", "random", "--log-every", "0").returncode == 2
