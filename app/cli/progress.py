"""Progress of long commands, on stderr.

On a terminal a tqdm bar; elsewhere (a log file, a pipe, a CI job) plain lines every
``interval_s`` seconds, ``detect atlo: 30/120 poses (25%), 8.1 s``. Either way the last line
gives the elapsed time and the rate: ``detect atlo: 120 poses in 32.4 s (3.7 poses/s)``.
:func:`set_quiet` silences them all (``--quiet``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Never, TextIO

if TYPE_CHECKING:
    from tqdm import tqdm

__all__ = ["ProgressBar", "progress_bar", "set_quiet", "stage"]

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Silence (True) or restore (False) every progress bar and stage line of this process."""
    global _QUIET
    _QUIET = quiet


def _plural(unit: str, n: float) -> str:
    return unit if n == 1 else unit + "s"


class ProgressBar:
    """A ``progress(done, total)`` callback: a tqdm bar on a terminal, lines elsewhere.

    Parameters
    ----------
    description : str
        What is being done, first on every line (``detect atlo``).
    unit : str
        What is counted (``pose``).
    stream : text stream, optional
        Where to write (default ``sys.stderr``).
    interval_s : float
        Off a terminal, the least time between two progress lines.
    terminal : bool, optional
        Draw a bar (default: when ``stream`` is a terminal).
    """

    def __init__(
        self,
        description: str,
        *,
        unit: str = "pose",
        stream: TextIO | None = None,
        interval_s: float = 10.0,
        terminal: bool | None = None,
    ) -> None:
        self.description = description
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = interval_s
        self.terminal = self.stream.isatty() if terminal is None else terminal
        self.done = 0
        self.total = 0
        self._start = time.perf_counter()
        self._last_line = self._start
        self._bar: tqdm[Never] | None = None

    def __call__(self, done: int, total: int) -> None:
        self.done, self.total = done, total
        if _QUIET:
            return
        if self.terminal:
            self._draw(done, total)
            return
        now = time.perf_counter()
        if done < total and now - self._last_line >= self.interval_s:
            self._last_line = now
            share = f" ({done / total:.0%})" if total else ""
            self.stream.write(
                f"{self.description}: {done}/{total} {_plural(self.unit, total)}{share}, "
                f"{now - self._start:.1f} s\n"
            )
            self.stream.flush()

    def _draw(self, done: int, total: int) -> None:
        from tqdm import tqdm

        bar = self._bar
        if bar is None:
            bar = self._bar = tqdm(
                total=total, desc=self.description, unit=self.unit, file=self.stream
            )
        bar.update(done - bar.n)

    def close(self) -> None:
        """End the bar; off a terminal, write the closing line (elapsed time and rate)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            return
        if _QUIET or self.terminal or self.done == 0:
            return
        elapsed = time.perf_counter() - self._start
        rate = f" ({self.done / elapsed:.2f} {_plural(self.unit, 2)}/s)" if elapsed > 0 else ""
        self.stream.write(
            f"{self.description}: {self.done} {_plural(self.unit, self.done)} in "
            f"{elapsed:.1f} s{rate}\n"
        )
        self.stream.flush()


@contextmanager
def progress_bar(
    description: str,
    *,
    unit: str = "pose",
    stream: TextIO | None = None,
    interval_s: float = 10.0,
) -> Iterator[ProgressBar]:
    """A :class:`ProgressBar`, closed on exit."""
    bar = ProgressBar(description, unit=unit, stream=stream, interval_s=interval_s)
    try:
        yield bar
    finally:
        bar.close()


@contextmanager
def stage(description: str, *, stream: TextIO | None = None) -> Iterator[None]:
    """A step without a count (a refit, a diagnosis): a line when it starts and when it ends.

    ``diagnose atlo ...`` then ``diagnose atlo: done in 12.3 s``, unless :func:`set_quiet`.
    """
    out = stream if stream is not None else sys.stderr
    start = time.perf_counter()
    if not _QUIET:
        out.write(f"{description} ...\n")
        out.flush()
    yield
    if not _QUIET:
        out.write(f"{description}: done in {time.perf_counter() - start:.1f} s\n")
        out.flush()
