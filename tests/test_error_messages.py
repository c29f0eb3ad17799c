"""Error messages are our own sentences naming the file or flag and what is wrong with it: a checkpoint that is
empty, random bytes, cut short or full of objects gets no advice of torch's; a malformed --set is shown a path
that works."""

import io
import os

import pytest
import torch

from mec import inspect
from mec.cli import SET_EXAMPLE
from missions import export
from rl import diagnose, evaluate, train
from rl.checkpoint import CheckpointError, load_checkpoint


class NotATensor:
    pass


def _bad_checkpoints(tiny_run):
    whole = (tiny_run / "checkpoint.pt").read_bytes()
    objects = io.BytesIO()
    torch.save({"x": NotATensor()}, objects)
    return {
        "empty": (b"", "the file is empty (0 bytes), not a checkpoint"),
        "random": (os.urandom(4096), "not a checkpoint: not the zip archive torch.save writes (4096 bytes"),
        "cut": (whole[: len(whole) // 3], "truncated: it begins as a torch checkpoint but its end is missing"),
        "objects": (objects.getvalue(), "holds objects other than tensors and plain values"),
    }


@pytest.mark.parametrize("kind", ["empty", "random", "cut", "objects"])
def test_a_bad_checkpoint_is_told_in_our_words_only(tiny_run, tmp_path, run_main, kind):
    data, sentence = _bad_checkpoints(tiny_run)[kind]
    path = tmp_path / f"{kind}.pt"
    path.write_bytes(data)
    with pytest.raises(CheckpointError) as refused:
        load_checkpoint(path)
    message = str(refused.value)
    assert message.startswith(f"checkpoint {path}: ") and sentence in message
    for library_advice in ("weights_only", "torch.load", "file an issue", "Weights only load failed"):
        assert library_advice not in message
    assert not message.rstrip().endswith(":")
    for main, argv in (
        (evaluate.main, ["--checkpoint", path]),
        (diagnose.main, ["--checkpoint", path]),
        (export.main, ["--checkpoint", path, "--out", tmp_path / "m.tlog"]),
    ):
        done = run_main(main, *argv)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and sentence in done.stderr


@pytest.mark.parametrize(
    ("main", "extra"),
    [(train.main, []), (inspect.main, []), (evaluate.main, ["--policy", "random"])],
)
def test_a_malformed_set_is_shown_a_path_that_works(run_main, main, extra):
    done = run_main(main, *extra, "--set", "channel.csi_error_rel")
    assert done.returncode == 2
    assert f"'channel.csi_error_rel' is not PATH=VALUE; e.g. --set {SET_EXAMPLE}" in done.stderr
    # and the example is one this CLI takes
    parser = {train.main: train.build_parser, inspect.main: inspect.build_parser}.get(main, evaluate.build_parser)()
    assert parser.parse_args([*extra, "--set", SET_EXAMPLE]).set == [tuple(SET_EXAMPLE.split("="))]
    assert train.config_from_args(train.build_parser().parse_args(["--set", SET_EXAMPLE])).env.params.channel
