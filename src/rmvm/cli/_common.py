"""Pieces shared by the subcommands: argument groups, option checks, input handling, output,
exit codes.

Options are checked in two steps, both before any file is read: ``type=`` helpers
(:func:`int_at_least`, :func:`positive_float`) and mutually exclusive groups refuse a bad
value or pair while parsing; :func:`validate_args` then runs the command's own ``validate``
(combinations), fills the defaults of ``--preset`` and has the library check the resulting
classifier or spectrum parameters (:meth:`rmvm.classifier.RMVMClassifier.check_params`),
naming the option in its message. Every refusal is one line ``rmvm CMD: error: ...`` and
exit code 2.
"""

from __future__ import annotations

import argparse
import copy
import json
import logging
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from rmvm.batch import BatchResult
from rmvm.cache import SpectrumCache, default_cache_dir
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation.augment import augment_copies as library_augment_copies
from rmvm.evaluation.errors import AugmentationError
from rmvm.evaluation.testsets import compute_batch, failure_rows  # noqa: F401 (subcommands)
from rmvm.laplacian import OPERATORS
from rmvm.matching import MATCHERS, matcher_params
from rmvm.model import TERMS
from rmvm.parallel import Backend, available_cores, make_backend
from rmvm.presets import DEFAULTS, PRESETS, preset_params
from rmvm.spectrum import Spectrum, SpectrumSettings
from rmvm.stats import EIGEN_MODELS
from rmvm.transforms import parse_transform

if TYPE_CHECKING:  # the classifier imports scikit-learn (slow): imported where it is used
    from rmvm.classifier import RMVMClassifier

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_PARTIAL = 0, 1, 2, 3


class CommandError(Exception):
    """A fatal, user-facing error: printed as one line, exit code 1."""


class UsageError(CommandError):
    """Arguments that argparse accepted but that do not make a valid call: exit code 2."""


class HelpFormatter(argparse.HelpFormatter):
    """Help texts may name values that are looked up only when the help is shown:
    ``%(preset_default)s``, the ``default`` preset's value of the option's parameter (its
    ``dest``, in :data:`rmvm.presets.DEFAULTS`), and those :func:`help_values` attaches to
    the option (values that need slower imports)."""

    def _expand_help(self, action: argparse.Action) -> str:
        lazy = getattr(action, "help_values", {})
        text = action.help or ""
        if "%(preset_default)" in text or lazy:
            action = copy.copy(action)
            if "%(preset_default)" in text:
                lazy = {**lazy, "preset_default": lambda: DEFAULTS[action.dest]}
            for key, value in lazy.items():
                setattr(action, key, value())
        return super()._expand_help(action)


def help_values(action: argparse.Action, **values: Callable[[], object]) -> None:
    """Let the help text of ``action`` name ``%(KEY)s`` for each keyword: the value its
    callable returns when the help is shown (:class:`HelpFormatter`)."""
    action.help_values = values  # type: ignore[attr-defined]


class ArgumentParser(argparse.ArgumentParser):
    """:class:`argparse.ArgumentParser` whose errors are one line, ``PROG: error: MESSAGE``
    (exit code 2), without the usage text; the subcommand parsers are of this class too,
    and all format their help with :class:`HelpFormatter`."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


# -- option types (argparse ``type=``): the value, or a one-line reason ------------------
def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def int_at_least(lo: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer of at least ``lo``."""
    def parse(text: str) -> int:
        value = _integer(text)
        if value < lo:
            raise argparse.ArgumentTypeError(
                f"must be 0 or more, got {value}" if lo == 0 else
                f"must be at least {lo}, got {value}")
        return value
    parse.__name__ = f"integer >= {lo}"
    return parse


#: ``type=`` of counts: at least 1.
positive_int = int_at_least(1)
#: ``type=`` of counts where 0 means something (none, all, one per core): 0 or more.
non_negative_int = int_at_least(0)


def positive_float(text: str) -> float:
    """An argparse ``type``: a finite number greater than 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _weight(text: str) -> float | str:
    """``--vector-weight``: ``auto`` or a number (the classifier checks its range)."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 'auto' or a number, got {text!r}") from None


def fraction(text: str) -> float:
    """An argparse ``type``: a number in ``(0, 1]``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text}")
    return value


def cascade_args(p: argparse.ArgumentParser) -> None:
    """``--cascade EPS`` / ``--no-cascade``: how ``predict`` scores (the model file does not
    say: ``cascade`` is an execution parameter)."""
    g = p.add_argument_group("scoring").add_mutually_exclusive_group()
    action = g.add_argument(
                   "--cascade", type=fraction, default=None, metavar="EPS", dest="cascade_tol",
                   help="match each mesh only against the classes that can still be its "
                   "class or hold more than EPS of its posterior (the top class is the "
                   "exhaustive one, every posterior within EPS of it; the others' scores "
                   "are upper bounds); in (0, 1], default %(default_cascade)g")
    help_values(action, default_cascade=lambda: DEFAULTS["cascade"])
    g.add_argument("--no-cascade", action="store_true",
                   help="match each mesh against every class (exact scores for all)")


def spectrum_args(p: argparse.ArgumentParser, operator: bool = True) -> None:
    g = p.add_argument_group("spectra")
    if operator:
        g.add_argument("--preset", choices=sorted(PRESETS), default="default",
                       help="a named set of choices (operator, p, eigenvalue model, term "
                       "weight) that explicit options override: 'paper' (Gasparetto & "
                       "Torsello's) or 'default' (the best measured)")
        g.add_argument("--laplacian", choices=sorted(OPERATORS), default=None,
                       help="discrete Laplace-Beltrami operator (preset default: "
                       f"%(preset_default)s; paper: {PRESETS['paper']['laplacian']})")
        g.add_argument("-p", "--n-eigs", type=int, default=None,
                       help="number of non-trivial eigenpairs, at least 1 (preset default: "
                       "%(preset_default)s)")
        g.add_argument("--max-vertices", type=int, default=None, metavar="N",
                       help="working resolution: decimate meshes with more than N vertices "
                       "to at most N (quadric edge collapse) before the eigensolve, at "
                       "least 100; recorded in the cache keys and the model (preset "
                       "default: %(preset_default)s, full resolution; benchmarks/bigmesh.md)")
        g.add_argument("--keep-holes", dest="fill_holes", action="store_const", const=False,
                       default=None, help="compute spectra of meshes as they are, holes and "
                       "cuts open (default preset: close every boundary loop first, which "
                       "makes the eigenvalues of scans with holes nearly those of the "
                       "closed surface; the paper preset keeps them open; docs/method.md "
                       "§2.8)")
        g.add_argument("--t", type=positive_float, help="Belkin kernel parameter t > 0 "
                       "(default: squared mean edge length of the unit-area mesh)")
        g.add_argument("--rho", type=positive_float, help="Belkin truncation radius > 0 in "
                       "units of h = 2 sqrt(t) (default 3)")
        g.add_argument("--kernel-distance", dest="distance", choices=("chord", "graph"),
                       help="belkin-geodesic: kernel on the edge-graph distance itself "
                       "(default) or on the chord length of surface-near pairs")
    cache = g.add_mutually_exclusive_group()
    cache.add_argument("--cache", type=Path, default=None,
                       help=f"spectra cache folder (default: {default_cache_dir()})")
    cache.add_argument("--no-cache", action="store_true",
                       help="do not read or write the cache")
    g.add_argument("--strict", action="store_true", help="any failed mesh is fatal")
    execution_args(p)


def execution_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("execution (results do not depend on it; one of these)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=non_negative_int, default=None, metavar="N",
                       help="local worker processes for spectra, class fitting and scoring "
                       f"(default {available_cores()}: one per core available; 1: this "
                       "process only; 0: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on a dask.distributed cluster, e.g. tcp://host:8786 "
                       "(pip install 'rmvm[distributed]')")
    where.add_argument("--dask-local", type=positive_int, metavar="N",
                       help="start a local Dask cluster of N (at least 1) single-threaded "
                       "workers")


def backend_of(args: argparse.Namespace) -> Backend:
    """The execution backend of ``--jobs``/``--scheduler``/``--dask-local``, made once per
    command (closed by :func:`close_backend`)."""
    backend = getattr(args, "_backend", None)
    if backend is None:
        if args.scheduler is not None and args.dask_local is not None:
            raise UsageError("give --scheduler or --dask-local, not both")
        if args.dask_local is not None and args.dask_local < 1:
            raise UsageError("--dask-local needs at least 1 worker")
        jobs = available_cores() if args.jobs is None else args.jobs
        backend = make_backend(jobs, scheduler=args.scheduler,
                               dask_local=args.dask_local)
        args._backend = backend
    return backend


def close_backend(args: argparse.Namespace, abort: bool = False) -> None:
    """Release the pool or cluster :func:`backend_of` started, if any; ``abort``: without
    waiting for tasks still running (:meth:`rmvm.parallel.Backend.abort`)."""
    backend = getattr(args, "_backend", None)
    if backend is not None:
        if abort:
            backend.abort()
        else:
            backend.close()
        args._backend = None


def model_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--matching", choices=sorted(MATCHERS), default=None,
                   help="matching strategy (preset default: "
                   "%(preset_default)s; sampled is faster, see benchmarks/speed-2026-12-13.md, "
                   "'Whole evaluation')")
    g.add_argument("--n-samples", type=int, default=None,
                   help="points per mesh of the sampled strategy and of the refined "
                   "strategy's start, at least 2 (default 300)")
    g.add_argument("--n-refine", type=int, default=None,
                   help="points of the refined strategy's closest-point refinement, at "
                   "least --n-samples (default 1000)")
    g.add_argument("--refine-iter", type=int, default=None,
                   help="closest-point iterations of the refined strategy, 0 or more "
                   "(default 10)")
    g.add_argument("--terms", choices=TERMS, default="both",
                   help="score terms: both, or one of them for ablations")
    g.add_argument("--no-correspondence", action="store_true",
                   help="match every mesh even when meshes share a triangulation")
    g.add_argument("--eigen-model", choices=EIGEN_MODELS, default=None,
                   help="eigenvalue model: per-class log-normals (the paper's), class "
                   "means with a pooled, shrunk covariance, a per-class mixture of "
                   "normals, one centred on each training spectrum (and each copy of "
                   "--augment-copies), or that mixture plus the same centres moved by "
                   "the damage seen on damaged copies of the training meshes (damage) "
                   "(preset default: %(preset_default)s)")
    g.add_argument("--damage-copies", type=positive_int, default=None, metavar="N",
                   help="damaged copies per training mesh of --eigen-model damage "
                   "(preset default: %(preset_default)s; computed once per mesh "
                   "and cached)")
    g.add_argument("--damage-vertices", type=non_negative_int, default=None, metavar="N",
                   help="working resolution of those copies: each is decimated to about N "
                   "vertices (at least 100) before its eigensolve, for meshes too large to "
                   "solve --damage-copies times; 0: the resolution of the spectra, which "
                   "is what a damaged test mesh is scored at (preset default: "
                   "%(preset_default)s)")
    g.add_argument("--gamma-model", choices=("class", "pooled"), default=None,
                   help="Gamma of the squared distances: per class (the paper's) or one "
                   "fitted to all classes' distances (preset default: "
                   "%(preset_default)s)")
    g.add_argument("--vector-weight", type=_weight, default=None, metavar="W",
                   help="weight >= 0 of the eigenvector (Gamma) term against the eigenvalue "
                   "term (1: the paper's plain sum), or 'auto': chosen from the training "
                   "meshes by calibrating the eigenvector term, at most 0.5 for a mesh "
                   "unlike every training mesh in topology or roughness (preset default: "
                   "%(preset_default)s)")
    g.add_argument("--shrinkage", type=float,
                   help="pooled covariance shrinkage in [0, 1] (--eigen-model damage, "
                   "pooled or mixture; default: Ledoit-Wolf)")
    g.add_argument("--pooling", type=float, metavar="A",
                   help="weight in (0, 1] of the pooled covariance against each class's own "
                   "(--eigen-model damage or pooled; 1: one covariance for all classes; "
                   "default: chosen by leave-one-out on the training set)")


#: Defaults of the protocol options (left ``None`` by the parser, so that an option given
#: where it does not apply is refused; :func:`protocol_defaults` fills them).
DEFAULT_FOLDS, DEFAULT_REPEATS, DEFAULT_SEED = 10, 1, 0


def protocol_args(p: argparse.ArgumentParser, demo: bool = False) -> None:
    g = p.add_argument_group("protocol")
    g.add_argument("--folds", type=int_at_least(2), default=None,
                   help="folds per class, at least 2 (default "
                   + (f"--poses, at most {DEFAULT_FOLDS})" if demo else f"{DEFAULT_FOLDS})"))
    g.add_argument("--repeats", type=positive_int, default=None,
                   help=f"repeats with seeds (default {DEFAULT_REPEATS})")
    g.add_argument("--seed", type=non_negative_int, default=None,
                   help=f"first seed, 0 or more (default {DEFAULT_SEED})")


def protocol_defaults(args: argparse.Namespace, folds: int | None = DEFAULT_FOLDS) -> None:
    """Fill ``--folds`` (with ``folds``; ``None`` leaves it), ``--repeats`` and ``--seed``
    where they were not given."""
    if args.folds is None:
        args.folds = folds
    if args.repeats is None:
        args.repeats = DEFAULT_REPEATS
    if args.seed is None:
        args.seed = DEFAULT_SEED


def output_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def apply_preset(args: argparse.Namespace) -> None:
    """Fill every option left unset (``None``) that names a classifier parameter from
    ``--preset`` (``default`` if absent) by :func:`rmvm.presets.preset_params`."""
    if not any(v is None and k in DEFAULTS for k, v in vars(args).items()):
        return  # nothing to fill (e.g. ``rmvm check``): the classifier need not be imported
    values = preset_params(getattr(args, "preset", None) or "default",
                           **_explicit_params(args))
    for key, value in values.items():
        if hasattr(args, key) and getattr(args, key) is None:
            setattr(args, key, value)


def _explicit_params(args: argparse.Namespace) -> dict:
    """The classifier parameters given explicitly: options of those names that are set."""
    from rmvm.classifier import EXECUTION_PARAMS

    return {k: v for k, v in vars(args).items()
            if k in DEFAULTS and k not in EXECUTION_PARAMS and v is not None}


def _classifier_params(args: argparse.Namespace) -> dict:
    """:func:`rmvm.presets.preset_params` of ``--preset`` under the options that are set;
    ``--t``, ``--rho``, ``--kernel-distance`` are the ``laplacian_params``."""
    explicit = _explicit_params(args)
    if "no_correspondence" in vars(args):
        explicit["correspondence"] = not args.no_correspondence
    operator = {k: getattr(args, k) for k in ("t", "rho", "distance")
                if getattr(args, k, None) is not None}
    if operator:
        explicit["laplacian_params"] = operator
    params = preset_params(getattr(args, "preset", None) or "default", **explicit)
    if operator and params["laplacian"] == "cotangent":
        raise UsageError("--t, --rho and --kernel-distance apply to the belkin operators, "
                         "not cotangent")
    if "distance" in operator and params["laplacian"] != "belkin-geodesic":
        raise UsageError("--kernel-distance applies to belkin-geodesic only")
    return params


# -- checking the options before any work -------------------------------------------------
#: Option of each classifier parameter that library messages name.
_OPTION_OF_PARAM = {"n_eigs": "-p/--n-eigs", "n_samples": "--n-samples",
                    "n_refine": "--n-refine", "refine_iter": "--refine-iter",
                    "shrinkage": "--shrinkage", "vector_weight": "--vector-weight",
                    "pooling": "--pooling",
                    "damage_copies": "--damage-copies",
                    "damage_vertices": "--damage-vertices", "max_vertices": "--max-vertices"}
_PARAM_WORD = re.compile(r"\b(" + "|".join(_OPTION_OF_PARAM) + r")\b")


def in_option_words(message: str) -> str:
    """``message`` of a library ``ValueError`` with parameter names replaced by the options
    that set them (``n_eigs`` -> ``-p/--n-eigs``)."""
    return _PARAM_WORD.sub(lambda m: _OPTION_OF_PARAM[m.group(1)], message)


def validate_args(args: argparse.Namespace) -> None:
    """Check the parsed options of a command and fill the defaults that depend on others,
    before any file is read.

    In order: the command's own ``validate(args)`` (set by its ``register``: combinations,
    defaults of options left ``None`` to tell given from omitted), the model options that
    the matching strategy or eigenvalue model would ignore, ``--preset``
    (:func:`apply_preset`), then the library's checks of the resulting parameters
    (:meth:`rmvm.classifier.RMVMClassifier.check_params`; :class:`SpectrumSettings` for
    ``check``'s ``-p``) and ``--augment-copies`` against the eigenvalue model.

    Raises
    ------
    UsageError
        One line naming the option (exit code 2).
    """
    command_check = getattr(args, "validate", None)
    if command_check is not None:
        command_check(args)
    options = vars(args)
    if "matching" in options:
        _check_model_combinations(args)
    apply_preset(args)
    if "jobs" in options and args.jobs is None:
        args.jobs = available_cores()
    try:
        if "preset" in options:
            from rmvm.classifier import RMVMClassifier

            RMVMClassifier(**_classifier_params(args)).check_params()
        elif "n_eigs" in options:
            SpectrumSettings(n_eigs=args.n_eigs)
    except ValueError as exc:
        raise UsageError(in_option_words(str(exc))) from None
    if getattr(args, "augment_copies", 0) > 0 and args.eigen_model != "mixture":
        raise UsageError(AUGMENT_NEEDS_MIXTURE)


def _check_model_combinations(args: argparse.Namespace) -> None:
    """Refuse model options given explicitly that the resolved matching strategy or
    eigenvalue model would ignore (before :func:`apply_preset` fills the others)."""
    params = _classifier_params(args)
    matching = params["matching"]
    for name in ("n_samples", "n_refine", "refine_iter"):
        value = getattr(args, name)
        if value is not None and not matcher_params(matching, {name: value}):
            raise UsageError(f"{_OPTION_OF_PARAM[name]} does not apply to --matching "
                             f"{matching}")
    if args.shrinkage is not None and params["eigen_model"] == "lognormal":
        raise UsageError("--shrinkage applies to --eigen-model damage, pooled or mixture, "
                         "not lognormal")
    for name in ("damage_copies", "damage_vertices"):
        if getattr(args, name) is not None and params["eigen_model"] != "damage":
            raise UsageError(f"{_OPTION_OF_PARAM[name]} applies to --eigen-model damage, "
                             f"not {params['eigen_model']}")
    if args.vector_weight is not None and params["terms"] != "both":
        raise UsageError(f"--vector-weight weighs the eigenvector term against the "
                         f"eigenvalue term: it does not apply to --terms {params['terms']}")
    if args.pooling is not None and params["eigen_model"] not in ("damage", "pooled"):
        raise UsageError(f"--pooling applies to --eigen-model damage or pooled, not "
                         f"{params['eigen_model']}")


def check_output(option: str, path: Path | None, *, folder: bool) -> None:
    """Refuse, before any work, an output path that cannot be written.

    The folder that will hold the output (``path`` itself with ``folder=True``, else its
    parent) is written to, or, when it does not exist yet, the nearest folder above it
    that does (where it will be created): a file is test-written there and removed.
    Nothing is created, so a run refused later leaves no empty folder behind, and a run
    never ends with its results unwritable after the work.

    Raises
    ------
    UsageError
        Naming the option, the path and the reason.
    """
    import tempfile

    if path is None:
        return
    if not folder and path.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name")
    if folder and path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file; give a folder")
    existing = (path if folder else path.parent).absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{option} {path}: {existing} is not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".rmvm-write-test-"):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write in {existing} "
                         f"({exc.strerror or exc.__class__.__name__})") from None


def check_augment(args: argparse.Namespace) -> None:
    """``--augment`` only with ``--augment-copies``, naming a known transformation (filled
    with ``partiality`` when not given)."""
    if args.augment is not None and args.augment_copies == 0:
        raise UsageError("--augment needs --augment-copies N (N at least 1)")
    if args.augment is None:
        args.augment = DEFAULT_AUGMENT
    try:
        parse_transform(f"{args.augment}:1")
    except ValueError as exc:
        raise UsageError(f"--augment: {exc}") from None


def settings_from_args(args: argparse.Namespace) -> SpectrumSettings:
    """The spectrum settings of the classifier the options describe."""
    from rmvm.classifier import RMVMClassifier

    return RMVMClassifier(**_classifier_params(args)).spectrum_settings()


def classifier_from_args(args: argparse.Namespace) -> RMVMClassifier:
    """The classifier the options describe (``--preset`` under the options given), on
    :func:`backend_of`."""
    from rmvm.classifier import RMVMClassifier

    return RMVMClassifier(**{**_classifier_params(args), "backend": backend_of(args)})


def resolve_inputs(items: Sequence[str]) -> tuple[list[Path], list[str] | None]:
    """Mesh files, or one dataset (manifest / class folder) which also gives labels."""
    if len(items) == 1 and (Path(items[0]).is_dir() or items[0].endswith(".csv")):
        dataset = load_dataset(items[0])
        return list(dataset.paths), list(dataset.labels)
    return [Path(p) for p in items], None


def spectrum_cache(args: argparse.Namespace) -> SpectrumCache | None:
    """The cache of ``--cache`` (``None`` with ``--no-cache``)."""
    return None if args.no_cache else SpectrumCache(args.cache)


def load_spectra(args: argparse.Namespace, paths: Sequence[Path], settings: SpectrumSettings, *,
                 mesh_hook=None, allow_empty: bool = False) -> BatchResult:
    """Spectra of ``paths`` with the cache, ``--jobs`` and ``--strict`` of ``args``.

    Failed meshes are named on standard error; with ``--strict`` any failure is fatal, and
    so is a batch where nothing succeeded (unless ``allow_empty``).
    """
    batch = compute_batch(paths, settings, cache=spectrum_cache(args),
                          progress=show_progress(args), mesh_hook=mesh_hook,
                          backend=backend_of(args))
    check_spectra(args, batch, paths, allow_empty)
    return batch


def check_spectra(args: argparse.Namespace, batch: BatchResult, paths: Sequence[Path],
                  allow_empty: bool = False) -> None:
    """Name the failed meshes of ``batch`` on standard error; raise for ``--strict`` or when
    nothing succeeded (unless ``allow_empty``)."""
    if batch.failures:
        for i in sorted(batch.failures):
            sys.stderr.write(f"rmvm: failed: {batch.failures[i]}\n")
        if args.strict:
            raise CommandError(f"{len(batch.failures)} of {len(paths)} meshes failed (--strict)")
    if not batch.ok and not allow_empty:
        raise CommandError("no mesh could be used")


def confusion_table(classes: Sequence[str], confusion: np.ndarray) -> str:
    width = max(5, max(len(c) for c in classes) + 1)
    lines = ["confusion (rows: true, columns: predicted)\n",
             " " * width + "".join(f"{c:>{width}}" for c in classes) + "\n"]
    for c, row in zip(classes, confusion, strict=True):
        lines.append(f"{c:>{width}}" + "".join(f"{v:>{width}d}" for v in row) + "\n")
    return "".join(lines)


def exit_code_for(batch: BatchResult) -> int:
    return EXIT_PARTIAL if batch.failures else EXIT_OK


def show_progress(args: argparse.Namespace) -> bool:
    """Progress bars on standard error unless ``--no-progress``, whatever the output format
    (``--json`` writes only stdout) and whether or not standard error is a terminal
    (:func:`rmvm._progress.progress_bar` writes whole lines to a file or pipe)."""
    return not getattr(args, "no_progress", True)


def out(text: str) -> None:
    sys.stdout.write(text)


def out_json(obj: dict) -> None:
    """``obj`` as one JSON document on standard output, floats to 12 significant digits
    (``100.0``, not ``99.99999999999997``: the last digits are rounding noise)."""
    sys.stdout.write(json.dumps(_rounded(obj), indent=2, default=_json_default) + "\n")


def _rounded(obj: object) -> object:
    """``obj`` with every float (also in numpy scalars and arrays) to 12 significant digits."""
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_rounded(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _rounded(obj.tolist())
    if isinstance(obj, np.generic):
        return _rounded(obj.item())
    if isinstance(obj, float) and np.isfinite(obj):
        return float(f"{obj:.12g}")
    return obj


def _json_default(obj: object) -> object:
    """What :func:`_rounded` leaves that JSON lacks: paths (numpy is converted there)."""
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def configure_logging(level: int) -> None:
    lvl = logging.WARNING if level == 0 else logging.INFO if level == 1 else (
        logging.DEBUG if level >= 2 else logging.ERROR)
    logging.basicConfig(level=lvl, format="rmvm: %(levelname)s: %(message)s", force=True)
    # The handler filters too: libraries that set their own loggers' levels (distributed
    # sets INFO on its own) would otherwise print below the level asked for.
    for handler in logging.getLogger().handlers:
        handler.setLevel(lvl)


#: Transformation of the ``--augment-copies`` when ``--augment`` is not given.
DEFAULT_AUGMENT = "partiality"


def augment_args(p: argparse.ArgumentParser) -> None:
    """``--augment-copies N`` and ``--augment NAME`` (training copies for partial meshes)."""
    p.add_argument("--augment-copies", type=non_negative_int, default=0, metavar="N",
                   help="train also on N cut copies of every training mesh (a transform at "
                   "seeded random strengths 1-5, see --augment), as eigenvalue-only centres "
                   "of --eigen-model mixture: for partial test meshes (default 0)")
    p.add_argument("--augment", default=None, metavar="NAME",
                   help="transformation of the --augment-copies (default "
                   f"{DEFAULT_AUGMENT})")


#: The usage error of ``--augment-copies`` without ``--eigen-model mixture``.
AUGMENT_NEEDS_MIXTURE = "--augment-copies needs --eigen-model mixture"


def augment_usage_error(exc: AugmentationError) -> UsageError:
    """The usage error of an :class:`~rmvm.evaluation.errors.AugmentationError`."""
    if exc.reason == "eigen_model":
        return UsageError(AUGMENT_NEEDS_MIXTURE)
    return UsageError(f"--augment: {exc}")


def augment_copies(args: argparse.Namespace, dataset: Dataset, ok: Sequence[int]
                   ) -> dict[str, list[Spectrum]]:
    """``--augment-copies`` transformed copies of the usable meshes, by mesh path.

    :func:`rmvm.evaluation.augment.augment_copies` with ``--augment`` and ``--seed`` (0
    without one); spectra go through :func:`load_spectra`.
    """
    if args.eigen_model != "mixture":
        raise UsageError(AUGMENT_NEEDS_MIXTURE)
    settings = settings_from_args(args)
    try:
        return library_augment_copies(
            dataset.paths, ok, n_copies=args.augment_copies, transform=args.augment,
            seed=int(getattr(args, "seed", 0)),  # fit has no --seed: 0, as evaluate's default
            compute=lambda paths, hook: load_spectra(args, paths, settings, mesh_hook=hook,
                                                     allow_empty=True))
    except AugmentationError as exc:
        raise augment_usage_error(exc) from None
