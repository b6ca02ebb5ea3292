"""``rmvm --version``: the version of the installed distribution, as pyproject.toml states it."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import rmvm
from rmvm.cli import main

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def _declared_version() -> str:
    return tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))["project"]["version"]


def test_version_flag_prints_the_package_version_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out, err = capsys.readouterr()
    assert out == f"rmvm {_declared_version()}\n"
    assert err == ""
    assert rmvm.__version__ == _declared_version()


def test_version_flag_needs_no_subcommand_in_a_fresh_process():
    proc = subprocess.run([sys.executable, "-m", "rmvm", "--version"], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"rmvm {_declared_version()}"
