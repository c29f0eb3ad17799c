"""Progress of the long-running CLIs: a tqdm bar on a terminal, a plain line every few seconds otherwise.

A bar redraws itself with carriage returns, which a terminal shows as one changing line but a log file keeps
as one ever longer line; so the bar is drawn only when the stream is a terminal and no interval was asked
for. Otherwise each line stands alone (``train: 12/300 episodes (4 %), 51 s, ~20 min left; ue_r -2.1``), at
most one per interval (``DEFAULT_LOG_EVERY_S``, or a CLI's ``--log-every``), and one more at the end.
Everything goes to stderr by default: stdout carries a CLI's results (``--json``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

#: Seconds between plain progress lines when the CLI is not told otherwise.
DEFAULT_LOG_EVERY_S = 10.0


def duration(seconds: float) -> str:
    """A wall time as a person reads it: 45 s, 12 min, 2.5 h."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    """Counts work done of a known total and shows it (module docstring); a context manager.

    total: units in all; unit: their name ("episodes"); desc: what the work is. enabled False shows nothing.
    log_every_s None: a bar on a terminal, else a line every DEFAULT_LOG_EVERY_S; a number: a line at that
    interval, terminal or not. initial: units done before (a resumed run). clock: for tests.
    """

    def __init__(
        self,
        total: int,
        *,
        unit: str,
        desc: str,
        enabled: bool = True,
        log_every_s: float | None = None,
        initial: int = 0,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if log_every_s is not None and not log_every_s > 0:
            raise ValueError(f"log_every_s = {log_every_s!r}: must be a number of seconds > 0")
        self.total, self.unit, self.desc = total, unit, desc
        self.done = initial
        self._initial = initial
        self._stream = stream if stream is not None else sys.stderr
        self._clock = clock
        self._started = clock()
        self._postfix = ""
        self._bar: Any = None
        self._enabled = enabled
        self._every_s = DEFAULT_LOG_EVERY_S if log_every_s is None else log_every_s
        self._last_line_at = self._started
        self._shown = initial
        if enabled and log_every_s is None and _is_terminal(self._stream):
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, initial=initial, unit=unit, desc=desc, file=self._stream, dynamic_ncols=True, leave=True
            )

    def update(self, n: int = 1, **postfix: object) -> None:
        """n more units done; postfix (name=value) is shown beside the count until replaced."""
        self.done += n
        if postfix:
            self._postfix = ", ".join(f"{k} {v}" for k, v in postfix.items())
        if not self._enabled:
            return
        if self._bar is not None:
            if postfix:
                self._bar.set_postfix_str(self._postfix, refresh=False)
            self._bar.update(n)
            return
        now = self._clock()
        if now - self._last_line_at >= self._every_s:
            self._line(now)

    def write(self, text: str, file: TextIO | None = None) -> None:
        """Print text (to file, default stdout) without breaking the bar: it is cleared and drawn again below."""
        file = file if file is not None else sys.stdout
        if self._bar is not None:
            self._bar.write(text, file=file)
        else:
            print(text, file=file, flush=True)

    def _line(self, now: float) -> None:
        elapsed = now - self._started
        share = self.done / self.total if self.total else 1.0
        text = f"{self.desc}: {self.done}/{self.total} {self.unit} ({100 * share:.0f} %), {duration(elapsed)}"
        rate_done = self.done - self._initial
        if 0 < rate_done and self.done < self.total:
            text += f", ~{duration(elapsed / rate_done * (self.total - self.done))} left"
        if self._postfix:
            text += f"; {self._postfix}"
        print(text, file=self._stream, flush=True)
        self._last_line_at = now
        self._shown = self.done

    def close(self) -> None:
        """The last line (plain mode, when the count moved since the last one), or the bar's end."""
        if not self._enabled:
            return
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.done != self._shown:
            self._line(self._clock())
        self._enabled = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
