"""The header every benchmark record starts with: command, commit, date, machine, versions.

A record (``benchmarks/results/*.md``, ``benchmarks/SPEED.md``) is written whole by the one
command its header names, so its figures all come from one run of one commit.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import scipy

import rmvm

ROOT = Path(__file__).resolve().parents[1]


def commit() -> str:
    """``git describe``-style commit of the working tree (``+dirty`` with uncommitted edits)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              check=False).stdout.strip()
    head = git("rev-parse", "--short=10", "HEAD") or "unknown"
    dirty = bool(git("status", "--porcelain", "--untracked-files=no", "--", "src"))
    return head + ("+dirty" if dirty else "")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    """CPU model, core count, load average at the start, Python and numerical versions."""
    cpu = cpu_model()
    load = " ".join(f"{v:.1f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return (f"{cpu}, {os.cpu_count()} cores (load average at start {load}); "
            f"{platform.platform()}; Python {platform.python_version()}, rmvm "
            f"{rmvm.__version__}, numpy {np.__version__}, scipy {scipy.__version__}")


def header(title: str, argv: list[str] | None = None) -> str:
    """Markdown header of a record: the title, then the exact command and where it ran."""
    args = sys.argv[1:] if argv is None else argv
    command = " ".join(["python", f"benchmarks/{Path(sys.argv[0]).name}", *args])
    return (f"# {title}\n\n"
            f"- command: `{command}`\n"
            f"- commit: {commit()}\n"
            f"- date: {dt.datetime.now().isoformat(timespec='seconds')}\n"
            f"- machine: {machine()}\n\n")
