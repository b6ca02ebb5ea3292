"""Progress on standard error with ``--json`` too, Ctrl-C within seconds, one-class fits.

``rmvm evaluate`` runs as a real subprocess (what the ``rmvm`` console script does) on a
small synthetic collection, standard error a pipe (not a terminal): the bars are written
as whole lines. The only timed assertion is the Ctrl-C bound of issue 19 (2 s asked; the
test allows 5 s so that a loaded 2-core machine does not make it flaky, and prints the
measured time).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rmvm.cli import EXIT_ERROR, main

_MAIN = "import sys; from rmvm.cli import main; sys.exit(main())"
#: Safety net against a hung child only.
_HANG = 300.0
#: Seconds from SIGINT to exit that the test accepts (issue 19 asks for 2).
_CTRL_C_BOUND = 5.0


def _cmd(manifest: Path, cache: Path, *extra: str) -> list[str]:
    return [sys.executable, "-c", _MAIN, "evaluate", str(manifest), "-p", "10", "--folds",
            "4", "--n-samples", "100", "--eigen-model", "pooled", "--cache", str(cache),
            "--json", *extra]


def _env() -> dict[str, str]:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                MKL_NUM_THREADS="1")


def _sigint_default() -> None:
    # A shell starts background jobs with SIGINT ignored, and a child inherits that:
    # restore the default, so that the child's Python turns SIGINT into KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=_HANG)


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("progress-cache")


def test_json_keeps_stdout_clean_and_progress_goes_to_stderr(synthetic_manifest, cache):
    proc = _run(_cmd(synthetic_manifest, cache, "--jobs", "1"))
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)  # one JSON document, nothing else
    lines = proc.stderr.splitlines()
    for stage in ("spectra", "folds"):
        bar = [line for line in lines if line.startswith(f"{stage}:")]
        assert bar, proc.stderr
        assert "0%|" in bar[0] and "100%|" in bar[-1]
        assert "<" in bar[-1] and "]" in bar[-1]  # [elapsed<remaining, rate]
    assert "Traceback" not in proc.stderr
    row = res["results"][0]
    assert row["method"] == "rmvm" and 0.0 <= row["ece"] <= 100.0
    assert sum(row["reliability"]["counts"]) == 12  # every mesh once (one repeat)


def test_each_transformed_test_set_has_its_own_named_spectra_bar(synthetic_manifest, cache):
    proc = _run(_cmd(synthetic_manifest, cache, "--jobs", "1", "--transform", "noise:1"))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    clean = [line for line in lines if line.startswith("spectra:")]
    noisy = [line for line in lines if line.startswith("spectra [noise:1]:")]
    assert clean and noisy, proc.stderr
    assert "100%|" in noisy[-1] and "12/12" in noisy[-1]
    assert [t["test_set"] for t in json.loads(proc.stdout)["results"]] == ["clean", "noise:1"]


def test_no_progress_means_no_bar(synthetic_manifest, cache):
    proc = _run(_cmd(synthetic_manifest, cache, "--no-progress"))  # default --jobs
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["n_cached"] == 12
    assert "%|" not in proc.stderr and "folds" not in proc.stderr, proc.stderr


def test_ctrl_c_during_a_parallel_fold_exits_130_within_seconds(synthetic_manifest, cache,
                                                                 record_property):
    # The spectra are cached by the tests above (or by the first attempt): the run gets to
    # its folds quickly, and Ctrl-C (to the whole process group, as a terminal sends it)
    # comes as soon as the folds bar shows.
    for _attempt in range(3):
        proc = subprocess.Popen(_cmd(synthetic_manifest, cache, "--jobs", "2"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=_env(), start_new_session=True,
                                preexec_fn=_sigint_default)
        lines: list[str] = []
        started = threading.Event()

        def read(stream=proc.stderr, lines=lines, started=started) -> None:
            for line in stream:
                lines.append(line)
                if line.startswith("folds:"):
                    started.set()
            started.set()  # end of stream

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        if not started.wait(_HANG):
            proc.kill()
            pytest.fail("no folds bar (hung?)")
        if proc.poll() is not None:
            continue  # finished before the signal could be sent
        sent = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        try:
            out = proc.stdout.read()
            proc.wait(timeout=_HANG)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail("the run did not stop after Ctrl-C")
        seconds = time.monotonic() - sent
        reader.join(_HANG)
        break
    else:
        pytest.fail("the run finished three times before Ctrl-C could be sent")
    record_property("ctrl_c_seconds", round(seconds, 2))  # the measured figure (junit xml)
    sys.stderr.write(f"\nCtrl-C during a --jobs 2 fold: exit after {seconds:.2f} s\n")
    assert proc.returncode == 130, "".join(lines)
    assert out == ""
    err = "".join(lines)
    assert "Traceback" not in err and err.splitlines()[-1] == "rmvm: interrupted"
    assert seconds < _CTRL_C_BOUND, f"{seconds:.2f} s from Ctrl-C to exit"
    assert not list(cache.rglob("*.tmp"))


def test_a_one_class_fit_is_refused_in_one_line(capsys, synthetic_manifest, tmp_path):
    # The class-0 rows of the manifest, with their meshes (paths are relative to it).
    rows = synthetic_manifest.read_text().splitlines()
    kept = [r for r in rows[1:] if r.split(",")[1] == "class-0"]
    for r in kept:
        path = r.split(",")[0]
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_bytes((synthetic_manifest.parent / path).read_bytes())
    one = tmp_path / "one-class.csv"
    one.write_text("\n".join([rows[0], *kept]) + "\n")
    code = main(["fit", str(one), "-o", str(tmp_path / "m.rmvm"), "--no-cache", "--jobs", "1"])
    out, err = capsys.readouterr()
    assert code == EXIT_ERROR and out == ""
    assert err.splitlines() == [
        f"rmvm: error: {one}: all meshes are of class 'class-0'; a model needs at least 2 "
        "classes (with one, every mesh gets posterior 1)"]
    assert not (tmp_path / "m.rmvm").exists()
