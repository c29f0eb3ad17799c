"""The command lines' one layer: the scenario flags, ``--config`` and ``--set``, and what an error exits with.

Every CLI of the project builds its parser with these functions and runs through ``run_cli``, so that a flag
means the same in each and an error ends each the same way. Exit status:

  0  done. A CLI may give other codes for outcomes of its own (missions.validate: 1 for violations found).
  1  a failure: one line ``<prog>: error: <type>: <message>`` on stderr; ``UAVMEC_DEBUG=1`` adds the traceback.
  2  bad input, named: argparse's usage errors (with the usage line), a ValueError (every config check raises
     one naming the field, and so do the checks here, naming the flag), an OSError about a file the user named
     (missing, unreadable); ``<prog>: error: <message>``.
  130, 143  interrupted by SIGINT (Ctrl-C) or SIGTERM (128 + the signal's number, as a shell reports a process
     the signal ended): one line ``<prog>: interrupted (SIGINT)``, followed by what the CLI was doing and how
     to go on where it says (rl.train: the episodes under way, the checkpoint that holds the rest, the command
     that resumes it). run_cli turns both signals into ``Interrupted`` (a KeyboardInterrupt), so that every
     ``finally`` runs: worker processes are closed, partial files removed, locks released.

The scenario flags: ``--ues K``, ``--uavs M``, ``--slots N`` (alias ``--episode-length N``, rl.train's name),
whole numbers >= 1, and ``--seed S``, a whole number >= 0. A count left out keeps the configuration's.

``--set PATH=VALUE`` and ``--config FILE`` address one namespace in every CLI, rl.train's TrainConfig:
``env.params.*`` (the system parameters), ``env.fleet.*`` (the flight chain), then rl.train's own fields
(``episodes``, ``mappo.*``). A CLI configures the part under its root (mec.inspect: ``env.params``;
rl.evaluate's baselines: ``env``; rl.train: all of it) and refuses a ``--set`` path outside it by name; a
``--config`` file is a JSON document of that namespace (a run's config.json is one), of which it reads the
part under its root. Precedence: the file (else the defaults), then the named flags, then each ``--set`` in
order.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import TypeVar

from mec.config_io import from_jsonable, parse_override, read_json_file, with_overrides
from mec.config_upgrade import upgrade_train_document
from mec.params import ScenarioParams
from mec.progress import DEFAULT_LOG_EVERY_S

T = TypeVar("T")

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2  # argparse's own code for usage errors, kept for every bad input

DEBUG_ENV = "UAVMEC_DEBUG"

#: Where the scenario sits in the shared namespace of --set and --config (module docstring).
SCENARIO_PATH = "env.params.scenario"
#: The two names of the episode length: --slots everywhere, --episode-length in rl.train since its first version.
SLOTS_FLAGS = ("--slots", "--episode-length")
#: Scenario flag dest -> ScenarioParams field.
_SCENARIO_FIELDS = {"ues": "num_ues", "uavs": "num_uavs", "slots": "num_slots"}
#: A --set that works in every CLI that takes --set (each configures env.params or more).
SET_EXAMPLE = "env.params.channel.csi_error_rel=0.1"


# --------------------------------------------------------------------------------------------------
# Values checked as they are parsed (argparse names the flag: "argument --ues: must be >= 1, got 0")


def integer_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= minimum."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


parse_count = integer_at_least(1)
parse_seed = integer_at_least(0)


def parse_positive_number(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{value} must be a finite number > 0")
    return value


# --------------------------------------------------------------------------------------------------
# The argument groups


def add_seed_argument(
    parser: argparse.ArgumentParser, *, default: int | None = 0, help_text: str | None = None
) -> None:
    """``--seed S`` (>= 0) into args.seed; default None means "the configuration's"."""
    shown = f"default {default}" if default is not None else "default: the configuration's"
    parser.add_argument(
        "--seed", type=parse_seed, default=default, metavar="S", help=help_text or f"random seed (>= 0; {shown})"
    )


def add_scenario_arguments(
    parser: argparse.ArgumentParser,
    *,
    slots_flag: str | None = SLOTS_FLAGS[0],
    seed_default: int | None = 0,
    seed_help: str | None = None,
    note: str = "",
) -> None:
    """``--ues K``, ``--uavs M``, ``--slots N`` (its alias after slots_flag, the name shown first; None: no
    episode-length flag) and ``--seed S`` into args.ues, args.uavs, args.slots, args.seed. The counts default
    to None (the configuration's: apply_scenario_arguments leaves them); note follows the default in the help,
    e.g. " or the checkpoint's"."""
    scenario = ScenarioParams()
    parser.add_argument(
        "--ues", type=parse_count, metavar="K", help=f"number of UEs K (>= 1; default {scenario.num_ues}{note})"
    )
    parser.add_argument(
        "--uavs", type=parse_count, metavar="M", help=f"number of UAVs M (>= 1; default {scenario.num_uavs}{note})"
    )
    if slots_flag is not None:
        if slots_flag not in SLOTS_FLAGS:
            raise ValueError(f"slots_flag = {slots_flag!r}: must be one of {SLOTS_FLAGS} or None")
        names = (slots_flag, *(f for f in SLOTS_FLAGS if f != slots_flag))
        parser.add_argument(
            *names,
            dest="slots",
            type=parse_count,
            metavar="N",
            help=f"slots N per episode (>= 1; default {scenario.num_slots}{note})",
        )
    add_seed_argument(parser, default=seed_default, help_text=seed_help)


def add_config_arguments(parser: argparse.ArgumentParser, *, root: str = "") -> None:
    """``--config FILE`` and ``--set PATH=VALUE`` (repeatable) into args.config and args.set, a list of
    (path, value); a --set that is not PATH=VALUE or lies outside root is refused as it is parsed."""
    reads = f"its {root} part" if root else "all of it"
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help=f"JSON to start from, in rl.train's TrainConfig layout (a run's config.json is one); read: {reads}",
    )
    parser.add_argument(
        "--set",
        type=_override_in(root),
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help=f"override one field, e.g. {SET_EXAMPLE} (repeatable)",
    )


def add_progress_arguments(parser: argparse.ArgumentParser) -> None:
    """``--log-every SECONDS`` and ``--no-progress`` into args.log_every (None: mec.progress's choice) and
    args.no_progress."""
    parser.add_argument(
        "--log-every",
        type=parse_positive_number,
        metavar="SECONDS",
        help="a plain progress line every SECONDS, terminal or not (default: a bar on a terminal, "
        f"else a line every {DEFAULT_LOG_EVERY_S:.0f} s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress at all")


def _override_in(root: str) -> Callable[[str], tuple[str, str]]:
    def parse(text: str) -> tuple[str, str]:
        try:
            path, value = parse_override(text)
        except ValueError:
            # parse_override's own example is relative to a dataclass; a --set path starts at rl.train's top.
            raise argparse.ArgumentTypeError(f"{text!r} is not PATH=VALUE; e.g. --set {SET_EXAMPLE}") from None
        if root and not path.startswith(f"{root}."):
            raise argparse.ArgumentTypeError(
                f"{text!r}: this command configures {root}.* only (the paths are rl.train's, from the top)"
            )
        return path, value

    return parse


# --------------------------------------------------------------------------------------------------
# From the parsed arguments to a configuration


def _relative(path: str, root: str) -> str:
    if not root:
        return path
    if not path.startswith(f"{root}."):
        raise ValueError(f"{path!r} is not under {root!r}")
    return path[len(root) + 1 :]


def load_config(args: argparse.Namespace, cls: type[T], default: T, *, root: str = "") -> T:
    """The configuration --config names (its part under root, as cls), or default without --config."""
    if args.config is None:
        return default
    where = f"--config {args.config}"
    data = upgrade_train_document(read_json_file(args.config, "--config"), where)
    for part in root.split(".") if root else ():
        if not isinstance(data, dict) or part not in data:
            raise ValueError(f"{where}: no {part!r} object at {root!r} (expected rl.train's TrainConfig layout)")
        data = data[part]
    return from_jsonable(cls, data, f"{where}: {root or cls.__name__}")


def apply_scenario_arguments(config: T, args: argparse.Namespace, *, root: str = "") -> T:
    """config with the scenario counts given (args.ues, args.uavs, args.slots when present and not None)."""
    for dest, name in _SCENARIO_FIELDS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        try:
            config = with_overrides(config, {_relative(f"{SCENARIO_PATH}.{name}", root): value})
        except ValueError as exc:
            flag = "/".join(SLOTS_FLAGS) if dest == "slots" else f"--{dest}"
            raise ValueError(f"{flag} {value}: {exc}") from None
    return config


def apply_set_arguments(config: T, args: argparse.Namespace, *, root: str = "") -> T:
    """config with each --set applied in order (ValueError naming the --set that does not fit)."""
    for path, value in args.set:
        relative = _relative(path, root)
        try:
            config = with_overrides(config, {relative: value})
        except ValueError as exc:
            raise ValueError(f"--set {path}={value}: {str(exc).removeprefix(f'override {relative!r}: ')}") from None
    return config


def configured(args: argparse.Namespace, cls: type[T], default: T, *, root: str = "") -> T:
    """load_config, then apply_scenario_arguments, then apply_set_arguments: for a CLI with no flags of its own
    in between."""
    config = apply_scenario_arguments(load_config(args, cls, default, root=root), args, root=root)
    return apply_set_arguments(config, args, root=root)


# --------------------------------------------------------------------------------------------------
# Errors -> exit status


def describe_error(exc: BaseException) -> str:
    """One line for an error: an OSError by its file and reason, anything else by its message."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return " ".join(str(exc).split()) or type(exc).__name__


def is_bad_input(exc: BaseException) -> bool:
    """Whether exc is the user's to fix (exit 2): a ValueError, or an OSError about a named file."""
    return isinstance(exc, ValueError) or (isinstance(exc, OSError) and exc.filename is not None)


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")


# --------------------------------------------------------------------------------------------------
# Interrupts: SIGINT and SIGTERM as an exception, so that every finally runs and the CLI says where it stopped

#: The signals a CLI ends on cleanly (exit 128 + the number).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; detail, when a CLI adds it, says what stopped and how to go on."""

    def __init__(self, signum: int = signal.SIGINT, detail: str = "") -> None:
        super().__init__(detail)
        self.signum = int(signum)
        self.detail = detail

    @property
    def exit_status(self) -> int:
        return 128 + self.signum

    @classmethod
    def of(cls, exc: KeyboardInterrupt, detail: str) -> Interrupted:
        """exc (an Interrupted, or Python's own KeyboardInterrupt: SIGINT) with detail."""
        return cls(getattr(exc, "signum", signal.SIGINT), detail)


def _raise_interrupted(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signum)


def _in_main_thread() -> bool:
    # Python lets only the main thread set signal handlers.
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _stop_handlers(handler: Callable[[int, FrameType | None], None]) -> Iterator[dict]:
    """handler for SIGINT and SIGTERM inside the block; yields the handlers before it, put back after."""
    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield previous
    finally:
        for s, before in previous.items():
            signal.signal(s, before)


@contextlib.contextmanager
def interrupts_raised() -> Iterator[None]:
    """SIGINT and SIGTERM raise Interrupted inside the block (the handlers before it are put back after)."""
    if not _in_main_thread():
        yield
        return
    with _stop_handlers(_raise_interrupted):
        yield


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held until the block ends, then handled as they would have been: for files that
    must be written together (a run's checkpoint and its metrics), so that an interrupt leaves all or none."""
    if not _in_main_thread():
        yield
        return
    received: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        received.append(signum)

    previous: dict = {}
    try:
        with _stop_handlers(hold) as previous:
            yield
    finally:
        if received:
            handler = previous[received[0]]
            if callable(handler):
                handler(received[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(received[0])


def run_cli(parser: argparse.ArgumentParser, argv: list[str] | None, body: Callable[[argparse.Namespace], int]) -> int:
    """Parse argv and run body(args); the exit status of the module docstring, never a traceback unless asked."""
    prog = parser.prog
    try:
        with interrupts_raised():
            return body(parser.parse_args(argv))
    except SystemExit as exc:  # argparse has printed its usage and message (or the help)
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or EXIT_OK
        print(f"{prog}: error: {exc.code}", file=sys.stderr)  # as Python prints a SystemExit("message")
        return EXIT_FAILURE
    except KeyboardInterrupt as exc:
        stop = exc if isinstance(exc, Interrupted) else Interrupted.of(exc, "")
        detail = f": {stop.detail}" if stop.detail else ""
        print(f"{prog}: interrupted ({signal.Signals(stop.signum).name}){detail}", file=sys.stderr)
        return stop.exit_status
    except Exception as exc:
        if _debug():
            traceback.print_exc()
        if is_bad_input(exc):
            print(f"{prog}: error: {describe_error(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        hint = "" if _debug() else f" (set {DEBUG_ENV}=1 for the traceback)"
        print(f"{prog}: error: {type(exc).__name__}: {describe_error(exc)}{hint}", file=sys.stderr)
        return EXIT_FAILURE
