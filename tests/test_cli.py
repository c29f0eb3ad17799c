"""The one CLI layer (mec.cli): every CLI's main(argv), in-process, refuses bad input with exit 2 and a message
naming the flag or file; the shared flags parse the same in each; other failures exit 1 in one line."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import pytest

from mec import best_response, inspect
from mec.cli import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    add_config_arguments,
    add_scenario_arguments,
    configured,
    run_cli,
)
from mec.core import EnvConfig
from mec.params import SystemParams
from missions import export, replay, validate
from rl import bench, compare, diagnose, evaluate, train
from rl.config import TrainConfig

# Each CLI with the scenario flags, the arguments it needs besides them, and whether it has --slots.
SCENARIO_CLIS = {
    "mec.inspect": (inspect.main, [], True),
    "mec.best_response": (best_response.main, [], True),
    "rl.train": (train.main, ["--no-progress"], True),
    "rl.evaluate": (evaluate.main, ["--policy", "random"], False),
    "missions.export": (export.main, ["--policy", "hover", "--out", "never-written.tlog"], True),
}
# Each CLI with --set and --config, its fixed arguments, and the root its --set paths must lie under.
CONFIG_CLIS = {
    "mec.inspect": (inspect.main, [], "env.params"),
    "mec.best_response": (best_response.main, [], "env.params"),
    "rl.train": (train.main, ["--no-progress"], ""),
    "rl.evaluate": (evaluate.main, ["--policy", "random"], "env"),
    "missions.export": (export.main, ["--policy", "hover", "--out", "never-written.tlog"], "env"),
}


def _bad(capsys: pytest.CaptureFixture, main: Callable[[list[str]], int], argv: list[str], *named: str) -> str:
    """main(argv) exits 2 and its stderr names each of named, after the program's name; returns stderr."""
    assert main(argv) == EXIT_BAD_INPUT, argv
    captured = capsys.readouterr()
    for text in named:
        assert text in captured.err, (argv, captured.err)
    assert "Traceback" not in captured.err and ": error: " in captured.err
    return captured.err


@pytest.mark.parametrize("name", sorted(SCENARIO_CLIS))
def test_bad_scenario_values_exit_2_naming_the_flag(name: str, capsys: pytest.CaptureFixture) -> None:
    main, fixed, has_slots = SCENARIO_CLIS[name]
    cases = [
        (["--ues", "0"], "--ues", "must be >= 1, got 0"),
        (["--uavs", "many"], "--uavs", "'many' is not a whole number"),
        (["--seed", "-1"], "--seed", "must be >= 0, got -1"),
    ]
    if has_slots:  # argparse names the flag by both its names: "argument --slots/--episode-length: ..."
        cases += [(["--slots", "0"], "--slots", "must be >= 1"), (["--episode-length", "-3"], "--episode-length", "")]
    for argv, flag, why in cases:
        err = _bad(capsys, main, [*fixed, *argv], flag, why)
        assert err.splitlines()[-1].startswith(f"python -m {name}: error: argument ")


@pytest.mark.parametrize("name", sorted(CONFIG_CLIS))
def test_bad_set_and_config_exit_2_naming_them(name: str, capsys: pytest.CaptureFixture, tmp_path) -> None:
    main, fixed, root = CONFIG_CLIS[name]
    _bad(capsys, main, [*fixed, "--set", "env.params.channel.csi_error_rel"], "argument --set", "PATH=VALUE")
    _bad(capsys, main, [*fixed, "--set", "env.params.channel.nonsense=1"], "--set env.params.channel.nonsense=1")
    _bad(capsys, main, [*fixed, "--set", "env.params.channel.csi_error_rel=1.5"], "--set", "csi_error_rel")
    if root:
        _bad(capsys, main, [*fixed, "--set", "mappo.epochs=3"], "argument --set", f"{root}.* only")
    missing = tmp_path / "absent.json"
    _bad(capsys, main, [*fixed, "--config", str(missing)], f"--config {missing}", "cannot read it")
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text("{not json")
    _bad(capsys, main, [*fixed, "--config", str(corrupt)], f"--config {corrupt}", "not JSON")
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"env": {"params": {"channel": {"bandwith_hz": 1e6}}}}))
    _bad(capsys, main, [*fixed, "--config", str(unknown)], f"--config {unknown}", "bandwith_hz")
    if root:
        no_env = tmp_path / "no_env.json"
        no_env.write_text(json.dumps({"channel": {"bandwidth_hz": 1e6}}))
        _bad(capsys, main, [*fixed, "--config", str(no_env)], f"--config {no_env}", "no 'env' object")


def test_the_other_clis_refuse_bad_input_with_2(capsys: pytest.CaptureFixture, tmp_path) -> None:
    absent = tmp_path / "absent"
    _bad(capsys, diagnose.main, ["--checkpoint", str(absent)], str(absent), "no such file")
    _bad(capsys, diagnose.main, ["--checkpoint", str(absent), "--episodes", "0"], "argument --episodes")
    _bad(capsys, diagnose.main, ["--checkpoint", str(absent), "--seed", "-2"], "argument --seed")
    _bad(capsys, compare.main, [str(absent)], str(absent), "not a run folder")
    _bad(capsys, compare.main, [str(absent), "--last", "0"], "argument --last")
    _bad(capsys, bench.main, ["--seconds", "0"], "argument --seconds", "> 0")
    _bad(capsys, validate.main, [str(absent)], str(absent), "cannot read it")
    _bad(capsys, validate.main, [str(absent), "--limits", str(absent)], f"--limits {absent}", "cannot read it")
    _bad(capsys, replay.main, [str(absent), "--to", "udpout:127.0.0.1:9"], str(absent))
    _bad(capsys, replay.main, [str(absent), "--to", "udpout:127.0.0.1:9", "--signing-key", str(absent)], str(absent))
    _bad(capsys, export.main, ["--checkpoint", str(absent), "--out", str(tmp_path / "x.tlog")], str(absent))
    _bad(capsys, evaluate.main, ["--checkpoint", str(absent), "--set", "env.fleet.workers=2"], "apply to baselines")
    export_checkpoint = ["--checkpoint", str(absent), "--out", str(tmp_path / "x.tlog")]
    _bad(capsys, export.main, [*export_checkpoint, "--set", "env.fleet.workers=2"], "apply to a baseline policy")
    assert not (tmp_path / "x.tlog").exists()


def test_argparse_usage_errors_keep_code_2_and_help_exits_0(capsys: pytest.CaptureFixture) -> None:
    _bad(capsys, inspect.main, ["--no-such-flag"], "unrecognized arguments: --no-such-flag", "usage:")
    _bad(capsys, evaluate.main, [], "one of the arguments --checkpoint --policy is required")
    assert inspect.main(["--help"]) == 0
    assert "--episode-length" in capsys.readouterr().out


def _scenario_of(parser: argparse.ArgumentParser, argv: list[str]) -> dict:
    args = vars(parser.parse_args(argv))
    return {key: args[key] for key in ("ues", "uavs", "slots", "seed")}


def test_the_shared_flags_parse_identically_in_every_cli() -> None:
    flags = ["--ues", "4", "--uavs", "2", "--slots", "7", "--seed", "3"]
    expected = {"ues": 4, "uavs": 2, "slots": 7, "seed": 3}
    assert _scenario_of(inspect.build_parser(), flags) == expected
    assert _scenario_of(best_response.build_parser(), flags) == expected
    assert _scenario_of(train.build_parser(), flags) == expected
    assert _scenario_of(export.build_parser(), [*flags, "--policy", "hover", "--out", "x"]) == expected
    # rl.train's own name for the episode length is an alias, in rl.train and everywhere else.
    alias = ["--ues", "4", "--uavs", "2", "--episode-length", "7", "--seed", "3"]
    assert _scenario_of(train.build_parser(), alias) == expected
    assert _scenario_of(inspect.build_parser(), alias) == expected
    # Left out, the counts are None ("the configuration's") everywhere; the seed is 0 but in rl.train (its config's).
    assert _scenario_of(inspect.build_parser(), [])["ues"] is None
    assert _scenario_of(train.build_parser(), [])["seed"] is None


def test_set_and_config_reach_the_same_parameters_in_every_cli(tmp_path) -> None:
    argv = ["--ues", "6", "--set", "env.params.channel.csi_error_rel=0.2", "--set", "env.params.scenario.num_uavs=3"]
    from_train = train.config_from_args(train.build_parser().parse_args(argv)).env.params
    from_inspect = inspect.params_from_args(inspect.build_parser().parse_args(argv))
    from_best = best_response.params_from_args(best_response.build_parser().parse_args(argv))
    assert from_train == from_inspect == from_best
    assert from_inspect.num_ues == 6 and from_inspect.num_uavs == 3 and from_inspect.channel.csi_error_rel == 0.2
    # A run's config.json is a --config for every CLI; each reads its part of it.
    run_config = TrainConfig.from_json(train.config_from_args(train.build_parser().parse_args(argv)).to_json())
    path = tmp_path / "config.json"
    path.write_text(run_config.to_json())
    read = ["--config", str(path)]
    assert inspect.params_from_args(inspect.build_parser().parse_args(read)) == run_config.env.params
    assert train.config_from_args(train.build_parser().parse_args(read)) == run_config
    env_args = evaluate.build_parser().parse_args(["--policy", "random", *read])
    assert configured(env_args, EnvConfig, EnvConfig(), root="env") == run_config.env
    export_args = export.build_parser().parse_args(["--policy", "hover", "--out", "x.tlog", *read])
    assert export.config_from_args(export_args).env == run_config.env
    # Precedence: the file, then the named flags, then each --set in order.
    later = inspect.build_parser().parse_args([*read, "--ues", "9", "--set", "env.params.scenario.num_ues=8"])
    assert inspect.params_from_args(later).num_ues == 8
    assert inspect.params_from_args(inspect.build_parser().parse_args([*read, "--ues", "9"])).num_ues == 9
    export_later = export.build_parser().parse_args(["--policy", "hover", "--out", "x", *read, "--ues", "9"])
    assert export.config_from_args(export_later).env.params.num_ues == 9


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prog")
    add_scenario_arguments(parser)
    add_config_arguments(parser, root="env.params")
    return parser


def _raising(exc: BaseException) -> Callable[[argparse.Namespace], int]:
    def body(args: argparse.Namespace) -> int:
        raise exc

    return body


def test_run_cli_maps_each_error_to_one_exit_status(capsys: pytest.CaptureFixture, monkeypatch) -> None:
    monkeypatch.delenv("UAVMEC_DEBUG", raising=False)
    assert run_cli(_parser(), [], lambda args: 0) == 0
    assert run_cli(_parser(), [], lambda args: 1) == 1  # a CLI's own outcome (missions.validate's violations)
    assert run_cli(_parser(), [], _raising(ValueError("--ues 3: too few"))) == EXIT_BAD_INPUT
    assert capsys.readouterr().err == "prog: error: --ues 3: too few\n"
    assert run_cli(_parser(), [], _raising(FileNotFoundError(2, "No such file or directory", "a.json"))) == 2
    assert capsys.readouterr().err == "prog: error: a.json: No such file or directory\n"
    # Not the user's to fix: a failure, exit 1, one line, no traceback unless asked.
    assert run_cli(_parser(), [], _raising(RuntimeError("worker died\nbadly"))) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert err == "prog: error: RuntimeError: worker died badly (set UAVMEC_DEBUG=1 for the traceback)\n"
    assert run_cli(_parser(), [], _raising(ConnectionResetError("peer gone"))) == EXIT_FAILURE
    capsys.readouterr()
    monkeypatch.setenv("UAVMEC_DEBUG", "1")
    assert run_cli(_parser(), [], _raising(RuntimeError("worker died"))) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert "Traceback" in err and err.endswith("prog: error: RuntimeError: worker died\n")
    assert run_cli(_parser(), [], _raising(KeyboardInterrupt())) == 130


def test_configured_applies_file_flags_then_sets(tmp_path) -> None:
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"env": {"params": {"scenario": {"num_ues": 11, "num_slots": 5}}}}))
    args = _parser().parse_args(["--config", str(path), "--slots", "6", "--set", "env.params.scenario.num_slots=4"])
    params = configured(args, SystemParams, SystemParams(), root="env.params")
    assert (params.num_ues, params.scenario.num_slots) == (11, 4)
    assert params.num_uavs == SystemParams().num_uavs  # what the file leaves out keeps its default
