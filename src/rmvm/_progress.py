"""Progress bars on standard error, the same for every stage.

:func:`progress_bar` is a :class:`tqdm.tqdm` bar whose line shows the count, the elapsed
time, the estimated time left and the rate (tqdm's default format: ``folds:  40%|####  |
4/10 [00:12<00:18, 3.0s/fold]``). On a terminal it redraws itself in place and is erased
at the end. When standard error is not a terminal (a log file, a pipe) the bar is written
as whole lines instead, at most one every :data:`LOG_INTERVAL` seconds besides the first
and the last, so that ``rmvm evaluate --json > out.json 2> log`` leaves a readable record
of how far the run got.

:func:`progress_bars` sets the default of the maps that are not told (the class fits and
scoring blocks of :class:`rmvm.classifier.RMVMClassifier`, see
:meth:`rmvm.parallel.Backend.map`); the command line turns it on unless ``--no-progress``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import IO, Any

__all__ = ["LOG_INTERVAL", "bars_by_default", "progress_bar", "progress_bars"]

#: Seconds between two lines of a bar written to a file or pipe (not a terminal).
LOG_INTERVAL = 30.0

_DEFAULT: ContextVar[bool] = ContextVar("rmvm_progress_bars", default=False)


@contextmanager
def progress_bars(enabled: bool) -> Iterator[None]:
    """Within the block, maps that are not told otherwise show a bar when ``enabled``."""
    token = _DEFAULT.set(bool(enabled))
    try:
        yield
    finally:
        _DEFAULT.reset(token)


def bars_by_default() -> bool:
    """What :func:`progress_bars` set (``False`` outside any such block)."""
    return _DEFAULT.get()


class _Lines:
    """A text stream that tqdm redraws on (``"\\r" + line``), written as whole lines."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        line = text.replace("\r", "").replace("\x1b[A", "").rstrip()
        if line:
            self.stream.write(line + "\n")

    def flush(self) -> None:
        self.stream.flush()


def progress_bar(*, total: int | None, desc: str, unit: str = "it", enabled: bool = True,
                 **kwargs: Any) -> Any:
    """A tqdm progress bar on standard error (see the module docstring).

    Parameters
    ----------
    total : int or None
        Steps expected (``None``: no estimate of the time left).
    desc, unit : str
        Label of the bar and of one step.
    enabled : bool
        ``False``: a disabled bar (updates cost nothing, nothing is written).
    **kwargs
        More :class:`tqdm.tqdm` arguments.

    Returns
    -------
    tqdm.tqdm
    """
    tqdm = _tqdm_class()
    stream = sys.stderr
    terminal = bool(getattr(stream, "isatty", lambda: False)())
    if not terminal:
        kwargs = {"file": _Lines(stream), "mininterval": LOG_INTERVAL,
                  "maxinterval": LOG_INTERVAL, "leave": True,
                  "ascii": True, "ncols": 100, **kwargs}
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled,
                **{"leave": False, **kwargs})


def _tqdm_class() -> Any:
    """The bar class of ``tqdm.auto`` (the notebook widget in Jupyter, the console bar
    elsewhere) without its ``asyncio`` part, which rmvm does not use and whose import
    (:mod:`asyncio`) costs a tenth of a second of every command's start-up
    (``benchmarks/startup.md``). Imported when a bar is made, not when rmvm is."""
    import warnings

    from tqdm.std import TqdmExperimentalWarning

    with warnings.catch_warnings():  # as tqdm.auto does: notebook mode is not a warning here
        warnings.simplefilter("ignore", category=TqdmExperimentalWarning)
        from tqdm.autonotebook import tqdm
    return tqdm
