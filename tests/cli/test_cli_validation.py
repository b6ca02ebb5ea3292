"""Every option is checked before any file is read: a bad value or a bad combination is one
line ``rmvm CMD: error: ...`` naming the option, exit code 2, never a traceback; model files
that are not models say so; failure messages use plain words.

The bad cases run ``main`` in-process on paths that do not exist, with every command body
replaced by one that fails the test: a check that came after reading would give exit code 1
(no such file) or reach the command body instead.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rmvm.cli import (
    EXIT_ERROR,
    EXIT_USAGE,
    _check,
    _correspond,
    _evaluate,
    _explain,
    _models,
    _spectrum,
    main,
)
from rmvm.cli._common import DEFAULT_FOLDS
from rmvm.evaluation.run_report import CORRESPONDENCE_PAIRS
from rmvm.parallel import available_cores

D = "no-such-dataset/labels.csv"  # datasets, meshes and models that do not exist
A, B = "no-such-train.csv", "no-such-test.csv"
M = "no-such-mesh.off"
MODEL = "no-such-model.rmvm"

_COMMANDS = ((_spectrum, "cmd_spectrum"), (_check, "cmd_check"), (_models, "cmd_fit"),
             (_models, "cmd_predict"), (_models, "cmd_retrieve"), (_evaluate, "cmd_evaluate"),
             (_evaluate, "cmd_demo"), (_correspond, "cmd_correspond"),
             (_explain, "cmd_explain"))


@pytest.fixture
def reached(monkeypatch, tmp_path):
    """Replace every command body (``register`` reads them when ``main`` builds the parser)
    by one that records its arguments; run in ``tmp_path``."""
    seen: list = []

    def body(args):
        seen.append(args)
        return 0

    for module, name in _COMMANDS:
        monkeypatch.setattr(module, name, body)
    monkeypatch.chdir(tmp_path)
    return seen


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors (type=, choices, exclusive groups)
        code = exc.code if isinstance(exc.code, int) else EXIT_ERROR
    out, err = capsys.readouterr()
    return code, out, err


def _fit(*extra: str) -> list[str]:
    return ["fit", D, "-o", "x.rmvm", *extra]


def _evaluate_args(*extra: str) -> list[str]:
    return ["evaluate", D, *extra]


def _cross(*extra: str) -> list[str]:
    return ["evaluate", "--train", A, "--test", B, *extra]


#: (argv, text the one error line must contain: the option it names).
BAD = [
    # spectrum (and the spectra / execution options every spectra command shares)
    (["spectrum", M, "-p", "0"], "-p/--n-eigs"),
    (["spectrum", M, "-p", "-3"], "-p/--n-eigs"),
    (["spectrum", M, "-p", "two"], "-p/--n-eigs"),
    (["spectrum", M, "--no-cache", "--cache", "c"], "--no-cache"),
    (["spectrum", M, "--jobs", "-1"], "--jobs"),
    (["spectrum", M, "--jobs", "2", "--dask-local", "2"], "--dask-local"),
    (["spectrum", M, "--dask-local", "0"], "--dask-local"),
    (["spectrum", M, "--scheduler", "tcp://127.0.0.1:1", "--dask-local", "2"], "--dask-local"),
    (["spectrum", M, "--laplacian", "belkin", "--t", "-1"], "--t"),
    (["spectrum", M, "--laplacian", "belkin", "--t", "nan"], "--t"),
    (["spectrum", M, "--laplacian", "belkin", "--rho", "0"], "--rho"),
    (["spectrum", M, "--t", "0.01"], "--t"),  # cotangent takes no kernel parameter
    (["spectrum", M, "--laplacian", "belkin", "--kernel-distance", "graph"],
     "--kernel-distance"),
    (["spectrum", M, "--laplacian", "nope"], "--laplacian"),
    # check
    (["check", M, "-p", "0"], "-p/--n-eigs"),
    (["check", M, "--model", "m.rmvm", "--no-spectrum"], "--model"),
    # fit: model options
    (_fit("-p", "0"), "-p/--n-eigs"),
    (_fit("--shrinkage", "2"), "--shrinkage"),
    (_fit("--shrinkage", "-0.1"), "--shrinkage"),
    (_fit("--shrinkage", "nan"), "--shrinkage"),
    (_fit("--pooling", "0"), "--pooling"),
    (_fit("--pooling", "1.5"), "--pooling"),
    (_fit("--eigen-model", "mixture", "--pooling", "0.5"), "--pooling"),
    (_fit("--vector-weight", "-1"), "--vector-weight"),
    (_fit("--vector-weight", "inf"), "--vector-weight"),
    (_fit("--vector-weight", "heavy"), "--vector-weight"),
    (_fit("--n-samples", "1"), "--n-samples"),
    (_fit("--n-samples", "500", "--n-refine", "400"), "--n-refine"),
    (_fit("--n-samples", "2000"), "--n-refine"),  # the default 1000 is then too small
    (_fit("--refine-iter", "-1"), "--refine-iter"),
    (_fit("--matching", "sampled", "--n-refine", "400"), "--n-refine"),
    (_fit("--matching", "sampled", "--refine-iter", "3"), "--refine-iter"),
    (_fit("--matching", "exact", "--n-samples", "100"), "--n-samples"),
    (_fit("--preset", "paper", "--n-refine", "400"), "--n-refine"),  # paper: sampled
    (_fit("--preset", "paper", "--shrinkage", "0.3"), "--shrinkage"),  # paper: lognormal
    (_fit("--eigen-model", "lognormal", "--shrinkage", "0.3"), "--shrinkage"),
    (_fit("--augment-copies", "-1"), "--augment-copies"),
    (_fit("--augment-copies", "2"), "--augment-copies"),  # needs --eigen-model mixture
    (_fit("--augment", "noise"), "--augment"),  # without --augment-copies
    (_fit("--eigen-model", "mixture", "--augment-copies", "2", "--augment", "melt"),
     "--augment"),
    (_fit("--jobs", "-2"), "--jobs"),
    (_fit("--jobs", "2", "--dask-local", "2"), "--dask-local"),
    (_fit("--no-cache", "--cache", "c"), "--no-cache"),
    (["fit", D], "-o/--output"),
    # predict, retrieve: the model is not read before the options are checked
    (["predict", MODEL, M, "--jobs", "-1"], "--jobs"),
    (["predict", MODEL, M, "--no-cache", "--cache", "c"], "--no-cache"),
    (["predict", MODEL, M, "--jobs", "2", "--dask-local", "2"], "--dask-local"),
    (["predict", MODEL, M, "--cascade", "0"], "--cascade"),
    (["predict", MODEL, M, "--cascade", "1.5"], "--cascade"),
    (["predict", MODEL, M, "--cascade", "-1e-3"], "--cascade"),
    (["predict", MODEL, M, "--cascade", "nan"], "--cascade"),
    (["predict", MODEL, M, "--cascade", "some"], "--cascade"),
    (["predict", MODEL, M, "--cascade", "0.01", "--no-cascade"], "--no-cascade"),
    (["retrieve", MODEL, M, "--label", "a", "--top", "-1"], "--top"),
    (["retrieve", MODEL, M, "--label", "a", "--jobs", "2", "--dask-local", "2"],
     "--dask-local"),
    # evaluate: ranges
    (_evaluate_args("-p", "-3"), "-p/--n-eigs"),
    (_evaluate_args("--folds", "1"), "--folds"),
    (_evaluate_args("--folds", "many"), "--folds"),
    (_evaluate_args("--repeats", "0"), "--repeats"),
    (_evaluate_args("--seed", "-1"), "--seed"),
    (_evaluate_args("--train-per-class", "0"), "--train-per-class"),
    (_evaluate_args("--correspondence-pairs", "-1", "--report", "r"), "--correspondence-pairs"),
    (_evaluate_args("--shrinkage", "2"), "--shrinkage"),
    (_evaluate_args("--vector-weight", "-1"), "--vector-weight"),
    (_evaluate_args("--n-samples", "1"), "--n-samples"),
    # evaluate: names
    (_evaluate_args("--methods", "nope"), "--methods"),
    (_evaluate_args("--methods", " , "), "--methods"),
    (_evaluate_args("--transform", "melt:2"), "--transform"),
    (_evaluate_args("--transform", "noise:9"), "--transform"),
    (_evaluate_args("--transform", "noise:3-1"), "--transform"),
    (_evaluate_args("--eigen-model", "mixture", "--augment-copies", "1", "--augment", "melt"),
     "--augment"),
    # evaluate: combinations
    (_evaluate_args("--train-per-class", "3", "--folds", "5"), "--train-per-class"),
    (_evaluate_args("--correspondence-pairs", "2"), "--correspondence-pairs"),  # no --report
    (_evaluate_args("--augment-copies", "2"), "--augment-copies"),
    (_evaluate_args("--augment", "noise"), "--augment"),
    (_evaluate_args("--no-cache", "--cache", "c"), "--no-cache"),
    (_evaluate_args("--jobs", "2", "--dask-local", "2"), "--dask-local"),
    (_evaluate_args("--jobs", "-1"), "--jobs"),
    (["evaluate"], "DATASET"),
    (["evaluate", "--train", A], "--train"),
    (["evaluate", D, "--train", A, "--test", B], "--train"),
    (_cross("--folds", "5"), "--folds"),
    (_cross("--train-per-class", "3"), "--train-per-class"),
    (_cross("--repeats", "2"), "--repeats"),
    (_cross("--seed", "1"), "--seed"),
    (_cross("--transform", "noise:1"), "--transform"),
    (_cross("--eigen-model", "mixture", "--augment-copies", "2"), "--augment-copies"),
    (_cross("--augment", "noise"), "--augment"),
    (_cross("--report", "r", "--correspondence-pairs", "2"), "--correspondence-pairs"),
    # demo (which writes its own collection: not before the options are checked)
    (["demo", "--classes", "1"], "--classes"),
    (["demo", "--poses", "1"], "--poses"),
    (["demo", "--folds", "1"], "--folds"),
    (["demo", "--repeats", "0"], "--repeats"),
    (["demo", "--seed", "-1"], "--seed"),
    (["demo", "-p", "0"], "-p/--n-eigs"),
    (["demo", "--shrinkage", "2"], "--shrinkage"),
    (["demo", "--jobs", "-1"], "--jobs"),
    (["demo", "--jobs", "2", "--dask-local", "2"], "--dask-local"),
    # correspond
    (["correspond", M, M], "-o MAP.txt"),
    (["correspond", M, M, "-o", "x.txt", "--n-eigs", "10"], "--n-eigs"),
    (["correspond", M, M, "-o", "x.txt", "--n-eigs", "2"], "--n-eigs"),
    (["correspond", M, M, "--json", "--orientation", "sideways"], "--orientation"),
    # explain
    (["explain", M, MODEL, "--top", "0"], "--top"),
    (["explain", M, MODEL, "--top", "-2"], "--top"),
    (["explain", M, MODEL, "--top", "three"], "--top"),
    (["explain", M, MODEL, "--vmax", "0"], "--vmax"),
    (["explain", M, MODEL, "--vmax", "nan"], "--vmax"),
    (["explain", M, MODEL, "--vmax", "-1"], "--vmax"),
    (["explain", M], "model"),
    # output paths that cannot be written, refused before the work
    (["spectrum", M, "--out", "/dev/null/x.npz"], "--out"),
    (["spectrum", M, "--out", "."], "--out"),  # a folder, not a file
    (["fit", D, "-o", "/dev/null/m.rmvm"], "-o/--output"),
    (_evaluate_args("--report", "/dev/null/report"), "--report"),
    (["demo", "--keep", "/dev/null/keep"], "--keep"),
    (["explain", M, MODEL, "-o", "/dev/null/x"], "-o/--output"),
    (["correspond", M, M, "-o", "/dev/null/m.txt"], "-o/--output"),
    (["correspond", M, M, "--ply", "/dev/null/p"], "--ply"),
    # model options that the other options would ignore
    (_fit("--eigen-model", "pooled", "--damage-copies", "4"), "--damage-copies"),
    (_fit("--eigen-model", "lognormal", "--damage-vertices", "500"), "--damage-vertices"),
    (_fit("--damage-vertices", "50"), "--damage-vertices"),  # 0 or at least 100
    (_fit("--damage-vertices", "-1"), "--damage-vertices"),
    (_fit("--terms", "eigenvalues", "--vector-weight", "2"), "--vector-weight"),
]


@pytest.mark.parametrize(("argv", "option"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_option_is_one_line_exit_2_before_any_file(capsys, reached, argv, option):
    code, out, err = _run(capsys, argv)
    assert code == EXIT_USAGE, err
    assert not reached, "the command ran"
    assert out == ""
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith(f"rmvm {argv[0]}: error: "), err
    assert option in err, err
    assert "Traceback" not in err and "usage:" not in err


#: (argv, attributes the command must see): values that must be accepted.
GOOD = [
    (["spectrum", M, "--jobs", "0"], {"jobs": 0}),  # 0: one per core
    (["spectrum", M], {"jobs": available_cores()}),  # default: the cores available
    (["spectrum", M, "--jobs", "1"], {"jobs": 1}),
    (["spectrum", M, "--laplacian", "belkin-geodesic", "--t", "0.01", "--rho", "2",
      "--kernel-distance", "chord"], {"t": 0.01}),
    (["check", M, "-p", "1"], {"n_eigs": 1}),
    (["retrieve", MODEL, M, "--label", "a", "--top", "0"], {"top": 0}),  # 0: all
    (["predict", MODEL, M, "--dask-local", "1"], {"dask_local": 1}),
    (_fit("--shrinkage", "0", "--vector-weight", "0"), {"shrinkage": 0.0}),
    (_fit("--shrinkage", "1"), {"shrinkage": 1.0}),
    (_fit("--vector-weight", "auto"), {"vector_weight": "auto"}),
    (_fit("--vector-weight", "2"), {"vector_weight": 2.0}),
    (_fit("--pooling", "1"), {"pooling": 1.0}),
    (_fit("--damage-vertices", "1000", "--damage-copies", "8"),
     {"damage_vertices": 1000, "damage_copies": 8}),
    (_fit("--damage-vertices", "0"), {"damage_vertices": 0}),
    (_fit("--preset", "paper", "--n-samples", "200"), {"matching": "sampled"}),
    (_fit("--n-refine", "300", "--refine-iter", "0"), {"n_refine": 300, "refine_iter": 0}),
    (_fit("--eigen-model", "mixture", "--augment-copies", "2", "--augment", "noise"),
     {"augment": "noise"}),
    (_fit("--eigen-model", "mixture", "--augment-copies", "2"), {"augment": "partiality"}),
    (_evaluate_args(), {"folds": DEFAULT_FOLDS, "repeats": 1, "seed": 0,
                        "correspondence_pairs": CORRESPONDENCE_PAIRS}),
    (_evaluate_args("--train-per-class", "3", "--repeats", "5"),
     {"train_per_class": 3, "repeats": 5}),
    (_evaluate_args("--report", "r", "--correspondence-pairs", "0"),
     {"correspondence_pairs": 0}),
    (_evaluate_args("--methods", "rmvm,shapedna", "--transform", "noise:1-3"), {}),
    (_cross("--methods", "rmvm,hks", "--report", "r"),
     {"folds": None, "repeats": None, "seed": None}),
    (["demo", "--classes", "2", "--poses", "2", "--folds", "2"], {"folds": 2, "seed": 0}),
    (["demo"], {"folds": None, "repeats": 1}),  # --folds: from --poses
    (["explain", M, MODEL], {"top": 5, "vmax": None, "label": None, "no_png": False}),
    (["explain", M, MODEL, "--top", "1", "--vmax", "0.5", "--label", "a", "-o", "d"],
     {"top": 1, "vmax": 0.5, "label": "a"}),
]


@pytest.mark.parametrize(("argv", "expected"), GOOD, ids=[" ".join(a) for a, _ in GOOD])
def test_good_options_reach_the_command(capsys, reached, argv, expected):
    code, _, err = _run(capsys, argv)
    assert code == 0 and err == "", err
    (args,) = reached
    assert {k: getattr(args, k) for k in expected} == expected


@pytest.mark.parametrize("argv", [["fit", "no-such-dir", "-o", "x.rmvm", "-p", "0"],
                                  ["evaluate", "no-such-dir", "--jobs", "2",
                                   "--dask-local", "2"]])
def test_bad_options_in_a_subprocess(tmp_path, argv):
    """The installed entry point, as a shell runs it (no in-process shortcuts)."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    done = subprocess.run([sys.executable, "-m", "rmvm", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == EXIT_USAGE
    assert done.stdout == "" and done.stderr.count("\n") == 1
    assert done.stderr.startswith(f"rmvm {argv[0]}: error: ")
    assert "Traceback" not in done.stderr


# ----------------------------------------------------------------------------- model files


@pytest.fixture(scope="module")
def model_bytes(tmp_path_factory) -> bytes:
    """A real (tiny) model file's content."""
    from rmvm.classifier import RMVMClassifier
    from rmvm.mesh import mesh_from_arrays
    from rmvm.persistence import save_model
    from rmvm.spectrum import compute_spectrum
    from rmvm.synthetic import make_collection

    shapes = make_collection(n_classes=2, n_poses=2, seed=0, n_vertices=(80, 100))
    spectra = [compute_spectrum(mesh_from_arrays(s.vertices, s.faces), n_eigs=6)
               for s in shapes]
    clf = RMVMClassifier(n_eigs=6, matching="sampled", n_samples=30)
    path = save_model(clf.fit(spectra, [s.label for s in shapes]),
                      tmp_path_factory.mktemp("model") / "m.rmvm")
    return path.read_bytes()


NOT_A_MODEL = "not an rmvm model file (not an .npz archive)\n"
TRUNCATED = ("not a readable rmvm model (truncated .npz archive: the file ends before the "
             "archive's table of contents)\n")


@pytest.mark.parametrize(("content", "expected"), [
    (lambda good: b"hi\n", NOT_A_MODEL),
    (lambda good: b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", NOT_A_MODEL),
    (lambda good: good[:300], TRUNCATED),  # the start of a real model file
    (lambda good: good[:-30], TRUNCATED),  # all but its end
    (lambda good: good[:200] + bytes(64) + good[264:],  # damaged in the middle
     "not a readable rmvm model (corrupt .npz archive: "),
], ids=["text", "mesh", "head", "all-but-end", "damaged"])
@pytest.mark.parametrize("command", ["predict", "retrieve"])
def test_model_file_errors_name_the_cause(capsys, tmp_path, model_bytes, content, expected,
                                          command):
    path = tmp_path / "model.rmvm"
    path.write_bytes(content(model_bytes))
    extra = ["--label", "class-0"] if command == "retrieve" else []
    code, out, err = _run(capsys, [command, str(path), str(tmp_path / M), *extra])
    assert code == EXIT_ERROR and out == ""
    assert err.startswith(f"rmvm: error: {path}: {expected}"), err
    assert err.count("\n") == 1
    assert "pickle" not in err and "Traceback" not in err


def test_a_fake_model_in_a_subprocess(tmp_path):
    (tmp_path / "fake.rmvm").write_text("hi\n")
    done = subprocess.run([sys.executable, "-m", "rmvm", "predict", "fake.rmvm", "a.off"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == EXIT_ERROR
    assert done.stderr == "rmvm: error: fake.rmvm: not an rmvm model file (not an .npz " \
                          "archive)\n"


# ----------------------------------------------------------------------------- plain words


def test_failed_meshes_are_reported_in_plain_words(capsys, tmp_path):
    garbage = tmp_path / "garbage.off"
    garbage.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8)))
    tiny = tmp_path / "tiny.off"
    tiny.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    code, _, err = _run(capsys, ["spectrum", str(garbage), str(tiny), "--no-cache",
                                 "--no-progress"])
    assert code == EXIT_ERROR
    lines = err.splitlines()
    assert len(lines) == 4, err
    assert lines[0] == "rmvm: WARNING: 2 of 2 meshes failed"
    assert lines[1].startswith(f"rmvm: failed: {garbage}: cannot be read as a mesh")
    assert lines[2].startswith(f"rmvm: failed: {tiny}: has 3 vertices")
    assert lines[3] == "rmvm: error: no mesh could be used"
    assert "BatchResult" not in err and "failures" not in err


def test_no_internal_names_in_the_cli_messages():
    """The strings the CLI prints name options and files, not classes or attributes."""
    source = "".join((Path(_common_file()).parent / f).read_text()
                     for f in ("__init__.py", "_common.py", "_evaluate.py", "_models.py",
                               "_check.py", "_spectrum.py", "_info.py"))
    calls = re.findall(r"(?:Error|out|write)\(\s*((?:f?\"[^\"]*\"\s*)+)", source)
    literals = ["".join(re.findall(r"\"([^\"]*)\"", c)) for c in calls]  # joined pieces
    assert len(literals) > 20
    words = [re.sub(r"\{[^}]*\}", "", m) for m in literals]  # placeholders are values
    internal = [m for m in words if re.search(r"\b[A-Z][a-z]+[A-Z]\w*|\b[a-z]+_[a-z_]+\b", m)]
    assert not internal, internal


def _common_file() -> str:
    from rmvm.cli import _common

    return _common.__file__


def test_json_floats_are_rounded_to_twelve_digits():
    from rmvm.cli._common import _rounded

    assert _rounded({"map": 99.99999999999997, "x": [np.float64(0.1 + 0.2)],
                     "n": 3, "s": "a"}) == {"map": 100.0, "x": [0.3], "n": 3, "s": "a"}


def test_report_without_matplotlib_is_refused_before_any_work(capsys, tmp_path, monkeypatch):
    """Without the ``report`` extra, ``--report`` is a usage error before any mesh is read
    (it used to fail with a traceback after the whole evaluation)."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else real(name, *a))
    missing = tmp_path / "no-such-folder"  # never read: the check comes first
    code, _, err = _run(capsys, ["evaluate", str(missing), "--report", str(tmp_path / "r")])
    assert code == EXIT_USAGE
    assert err.strip() == ("rmvm evaluate: error: --report needs matplotlib: pip install "
                           "'rmvm[report]'")
    assert not (tmp_path / "r").exists()


def test_libraries_that_set_their_own_log_level_stay_quiet(capsys):
    """``distributed`` sets INFO on its own loggers; at the default level nothing of it is
    printed (it printed 33 INFO lines per ``--dask-local`` run), with ``-v`` it is."""
    import logging

    from rmvm.cli._common import configure_logging

    chatty = logging.getLogger("distributed.test-chatty")
    chatty.setLevel(logging.INFO)
    try:
        configure_logging(0)
        chatty.info("scheduler at tcp://...")
        assert capsys.readouterr().err == ""
        configure_logging(1)
        chatty.info("scheduler at tcp://...")
        assert "scheduler at" in capsys.readouterr().err
    finally:
        chatty.setLevel(logging.NOTSET)
        configure_logging(0)
