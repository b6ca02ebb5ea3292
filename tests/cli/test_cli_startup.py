"""Start-up: the command line imports the heavy dependencies only in the commands that use
them, and its help texts none (a structural check of ``sys.modules`` in a fresh interpreter,
not a timing; benchmarks/startup.md has the times)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from helpers import bumpy_ellipsoid

#: Imported by no part of building the parser, of any help text or of ``rmvm check``.
HEAVY = ("sklearn", "trimesh", "matplotlib", "distributed", "dask", "scipy.stats",
         "scipy.spatial", "scipy.optimize", "scipy.special", "asyncio", "rmvm.classifier",
         "rmvm.evaluation.run")


def _loaded(code: str) -> dict[str, bool]:
    """Which of :data:`HEAVY` are in ``sys.modules`` after running ``code`` in a fresh
    interpreter."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", [
    "import rmvm.cli",
    "import rmvm",
    # building every subcommand's parser (what ``rmvm --help`` and any command do)
    "import rmvm.cli; rmvm.cli.build_parser()",
])
def test_import_and_parser_import_nothing_heavy(code: str) -> None:
    loaded = _loaded(code)
    assert not any(loaded.values()), [m for m, yes in loaded.items() if yes]


#: Every subcommand ("" for ``rmvm --help`` itself).
SUBCOMMANDS = ("", "spectrum", "check", "fit", "predict", "retrieve", "evaluate", "demo",
               "correspond", "explain", "info")


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_help_imports_nothing_heavy(command: str) -> None:
    """``rmvm [COMMAND] --help`` as the console script runs it (its help texts show the
    preset defaults and the method names) imports none of :data:`HEAVY`."""
    argv = [*command.split(), "--help"]
    loaded = _loaded("from rmvm.cli import main\n"
                     "try:\n"
                     f"    main({argv!r})\n"
                     "except SystemExit as exc:\n"
                     "    assert exc.code == 0, exc.code")
    assert not any(loaded.values()), [m for m, yes in loaded.items() if yes]


def test_check_imports_nothing_heavy(tmp_path) -> None:
    """``rmvm check`` of a mesh (its spectrum included) needs none of them either."""
    mesh = bumpy_ellipsoid(subdivisions=2)
    path = tmp_path / "m.off"
    with path.open("w") as f:
        f.write(f"OFF\n{mesh.n_vertices} {len(mesh.faces)} 0\n")
        f.writelines(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in mesh.vertices)
        f.writelines(f"3 {a} {b} {c}\n" for a, b, c in mesh.faces)
    loaded = _loaded("from rmvm.cli import main\n"
                     f"assert main(['check', {str(path)!r}, '-p', '5', '--json']) == 0")
    assert not any(loaded.values()), [m for m, yes in loaded.items() if yes]


def test_lazy_names_still_resolve() -> None:
    """``from rmvm import X`` for every name of ``rmvm.__all__`` (and of
    ``rmvm.evaluation.__all__``) still gives the object of the defining module."""
    import rmvm
    import rmvm.evaluation

    for package in (rmvm, rmvm.evaluation):
        for name in package.__all__:
            assert getattr(package, name) is not None
        assert set(package.__all__) <= set(dir(package))
    from rmvm import RMVMClassifier
    from rmvm.classifier import RMVMClassifier as defined

    assert RMVMClassifier is defined
    with pytest.raises(AttributeError):
        rmvm.no_such_name  # noqa: B018


def test_help_texts_still_show_the_preset_defaults(capsys) -> None:
    """The help values looked up when the help is shown (``%(preset_default)s``)."""
    from rmvm.cli import main
    from rmvm.presets import preset_params

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    defaults = preset_params()
    assert f"preset default: {defaults['laplacian']}; paper: belkin" in text
    assert f"preset default: {defaults['eigen_model']})" in text
    assert "available: hks, rmvm, rmvm-eigenvalues" in text
    assert "%(" not in text
