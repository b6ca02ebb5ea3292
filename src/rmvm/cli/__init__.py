"""The ``rmvm`` command line: argparse subcommands over the library, nothing else.

One module per group of subcommands (``_spectrum``, ``_models``: fit/predict/retrieve,
``_evaluate``: evaluate/demo, ``_check``: mesh diagnosis, ``_correspond``: dense maps,
``_explain``: where a mesh departs from its class, ``_info``), each with a
``register(subparsers)``; shared
argument groups and output helpers live in ``_common``. ``main(argv)`` can be called
in-process (tests do).

Exit codes
----------
0  success.
1  error: bad input, unreadable dataset or model, failed run (one line on standard error).
2  usage error: an unknown option, an option value out of range, or options that do not
   go together; one line ``rmvm CMD: error: ...`` on standard error, before any file is
   read (:func:`rmvm.cli._common.validate_args`).
3  finished, but some meshes failed (each named on standard error; the others' results are
   printed). ``--strict`` turns any failed mesh into exit code 1 with no results.
130  interrupted (Ctrl-C, SIGINT): the one line ``rmvm: interrupted`` on standard error, no
   results, within about a second at any stage: with ``--jobs N`` the tasks not started
   are cancelled and the workers ended (:meth:`rmvm.parallel.Backend.abort`). Cache
   entries already written are complete (atomic writes) and are reused by the next run;
   an interrupted write leaves nothing behind.

Progress bars go to standard error unless ``--no-progress``, with ``--json`` too (standard
output then holds the JSON document only); see :mod:`rmvm._progress`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from rmvm._errors import RMVMError
from rmvm._progress import progress_bars
from rmvm._version import __version__
from rmvm.cli import _check, _correspond, _evaluate, _explain, _info, _models, _spectrum
from rmvm.cli._common import (
    EXIT_ERROR,
    EXIT_OK,
    EXIT_PARTIAL,
    EXIT_USAGE,
    ArgumentParser,
    CommandError,
    UsageError,
    close_backend,
    configure_logging,
    show_progress,
    validate_args,
)

__all__ = ["EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE",
           "build_parser", "main"]

#: Exit code after Ctrl-C (SIGINT): 128 + 2, as shells report a SIGINT death.
EXIT_INTERRUPTED = 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rmvm`` command; returns the exit code.

    Argument errors of the parser itself (an unknown option, a value its ``type`` refuses)
    exit through ``SystemExit(2)`` as argparse does; the checks of :func:`validate_args`
    return :data:`EXIT_USAGE`. Both print one line ``rmvm CMD: error: ...``.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose - args.quiet)
    previous = _interrupt_this_process_only()
    interrupted = False
    try:
        validate_args(args)  # every option, before any file is read
        with progress_bars(show_progress(args)):
            return int(args.func(args) or EXIT_OK)
    except UsageError as exc:
        sys.stderr.write(f"rmvm {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except (CommandError, RMVMError, FileNotFoundError) as exc:
        sys.stderr.write(f"rmvm: error: {exc}\n")
        return EXIT_ERROR
    except KeyboardInterrupt:
        interrupted = True
        close_backend(args, abort=True)
        sys.stderr.write("rmvm: interrupted\n")
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        close_backend(args, abort=interrupted)


def _interrupt_this_process_only() -> Callable | int | None:
    """Make SIGINT a KeyboardInterrupt in this process only; returns the previous handler.

    A terminal's Ctrl-C reaches the whole process group, so the ``--jobs`` workers (forked
    with this handler) get it too. A worker killed mid-task breaks the process pool: the
    workers print tracebacks and the exit can hang. With this handler a worker ignores the
    signal (the pool's workers also ignore it themselves), while this process raises
    ``KeyboardInterrupt`` and ends the workers (:meth:`rmvm.parallel.Backend.abort`).
    ``None`` (nothing changed) off the main thread, or when SIGINT was not the default.
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return None  # ignored, or someone else's handler: leave it alone
    pid = os.getpid()

    def handler(signum: int, frame: object) -> None:
        if os.getpid() == pid:
            raise KeyboardInterrupt

    return signal.signal(signal.SIGINT, handler)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all subcommands."""
    parser = ArgumentParser(
        prog="rmvm",
        description="Riemannian Metric Variation Model: learn per-class statistical models "
                    "of Laplace-Beltrami spectra, classify and retrieve deformable shapes.",
    )
    parser.add_argument("--version", action="version", version=f"rmvm {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    parser.add_argument("-q", "--quiet", action="count", default=0, help="less log output")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (_spectrum, _check, _models, _evaluate, _correspond, _explain, _info):
        module.register(sub)
    return parser
