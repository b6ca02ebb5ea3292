"""Pieces shared by the subcommands: argument groups, input handling, output, exit codes."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rmvm.batch import BatchResult
from rmvm.cache import SpectrumCache, default_cache_dir
from rmvm.classifier import EXECUTION_PARAMS, RMVMClassifier
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation.augment import augment_copies as library_augment_copies
from rmvm.evaluation.errors import AugmentationError
from rmvm.evaluation.testsets import compute_batch, failure_rows  # noqa: F401 (subcommands)
from rmvm.laplacian import OPERATORS
from rmvm.matching import MATCHERS
from rmvm.model import TERMS
from rmvm.parallel import Backend, make_backend
from rmvm.presets import PRESETS, preset_params
from rmvm.spectrum import Spectrum, SpectrumSettings
from rmvm.stats import EIGEN_MODELS

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_PARTIAL = 0, 1, 2, 3

#: The classifier's defaults (the ``default`` preset), for the help texts.
_DEFAULTS = preset_params()


class CommandError(Exception):
    """A fatal, user-facing error: printed as one line, exit code 1."""


class UsageError(CommandError):
    """Arguments that argparse accepted but that do not make a valid call: exit code 2."""


def spectrum_args(p: argparse.ArgumentParser, operator: bool = True) -> None:
    g = p.add_argument_group("spectra")
    if operator:
        g.add_argument("--preset", choices=sorted(PRESETS), default="default",
                       help="a named set of choices (operator, p, eigenvalue model, term "
                       "weight) that explicit options override: 'paper' (Gasparetto & "
                       "Torsello's) or 'default' (the best measured)")
        g.add_argument("--laplacian", choices=sorted(OPERATORS), default=None,
                       help="discrete Laplace-Beltrami operator (preset default: "
                       f"{_DEFAULTS['laplacian']}; paper: {PRESETS['paper']['laplacian']})")
        g.add_argument("-p", "--n-eigs", type=int, default=None,
                       help="number of non-trivial eigenpairs (preset default: "
                       f"{_DEFAULTS['n_eigs']})")
        g.add_argument("--t", type=float, help="Belkin kernel parameter t (default: squared "
                       "mean edge length of the unit-area mesh)")
        g.add_argument("--rho", type=float, help="Belkin truncation radius in units of "
                       "h = 2 sqrt(t) (default 3)")
        g.add_argument("--kernel-distance", dest="distance", choices=("chord", "graph"),
                       help="belkin-geodesic: kernel on the edge-graph distance itself "
                       "(default) or on the chord length of surface-near pairs")
    g.add_argument("--cache", type=Path, default=None,
                   help=f"spectra cache folder (default: {default_cache_dir()})")
    g.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    g.add_argument("--strict", action="store_true", help="any failed mesh is fatal")
    execution_args(p)


def execution_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("execution (results do not depend on it)")
    g.add_argument("--jobs", type=int, default=1,
                   help="local worker processes for spectra, class fitting and scoring "
                   "(default 1: this process; 0: one per core)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a dask.distributed cluster, e.g. tcp://host:8786 "
                   "(pip install 'rmvm[distributed]')")
    g.add_argument("--dask-local", type=int, metavar="N",
                   help="start a local Dask cluster of N single-threaded workers")


def backend_of(args: argparse.Namespace) -> Backend:
    """The execution backend of ``--jobs``/``--scheduler``/``--dask-local``, made once per
    command (closed by :func:`close_backend`)."""
    backend = getattr(args, "_backend", None)
    if backend is None:
        if args.scheduler is not None and args.dask_local is not None:
            raise UsageError("give --scheduler or --dask-local, not both")
        if args.dask_local is not None and args.dask_local < 1:
            raise UsageError("--dask-local needs at least 1 worker")
        backend = make_backend(args.jobs, scheduler=args.scheduler,
                               dask_local=args.dask_local)
        args._backend = backend
    return backend


def close_backend(args: argparse.Namespace) -> None:
    """Release the pool or cluster :func:`backend_of` started, if any."""
    backend = getattr(args, "_backend", None)
    if backend is not None:
        backend.close()
        args._backend = None


def model_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--matching", choices=sorted(MATCHERS), default=None,
                   help="matching strategy (preset default: "
                   f"{_DEFAULTS['matching']}; sampled is faster, see benchmarks/SPEED.md, "
                   "'Whole evaluation')")
    g.add_argument("--n-samples", type=int, default=None,
                   help="points per mesh of the sampled strategy and of the refined "
                   "strategy's start (default 300)")
    g.add_argument("--n-refine", type=int, default=None,
                   help="points of the refined strategy's closest-point refinement "
                   "(default 1000)")
    g.add_argument("--refine-iter", type=int, default=None,
                   help="closest-point iterations of the refined strategy (default 10)")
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
                   f"(preset default: {_DEFAULTS['eigen_model']})")
    g.add_argument("--damage-copies", type=int, default=None, metavar="N",
                   help="damaged copies per training mesh of --eigen-model damage "
                   f"(preset default: {_DEFAULTS['damage_copies']}; computed once per mesh "
                   "and cached)")
    g.add_argument("--gamma-model", choices=("class", "pooled"), default=None,
                   help="Gamma of the squared distances: per class (the paper's) or one "
                   "fitted to all classes' distances (preset default: "
                   f"{_DEFAULTS['gamma_model']})")
    g.add_argument("--vector-weight", type=float, default=None,
                   help="weight of the eigenvector (Gamma) term against the eigenvalue "
                   "term (1: the paper's plain sum; preset default: "
                   f"{_DEFAULTS['vector_weight']:g})")
    g.add_argument("--shrinkage", type=float,
                   help="pooled covariance shrinkage in [0, 1] (default: Ledoit-Wolf)")


def protocol_args(p: argparse.ArgumentParser, folds: int | None = 10) -> None:
    g = p.add_argument_group("protocol")
    g.add_argument("--folds", type=int, default=folds,
                   help="folds per class (default 10" + ("" if folds else "; demo: poses") + ")")
    g.add_argument("--repeats", type=int, default=1, help="repeats with seeds (default 1)")
    g.add_argument("--seed", type=int, default=0, help="first seed (default 0)")


def output_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def apply_preset(args: argparse.Namespace) -> None:
    """Fill every option left unset (``None``) that names a classifier parameter from
    ``--preset`` (``default`` if absent) by :func:`rmvm.presets.preset_params`."""
    values = preset_params(getattr(args, "preset", None) or "default",
                           **_explicit_params(args))
    for key, value in values.items():
        if hasattr(args, key) and getattr(args, key) is None:
            setattr(args, key, value)


def _explicit_params(args: argparse.Namespace) -> dict:
    """The classifier parameters given explicitly: options of those names that are set."""
    return {k: v for k, v in vars(args).items()
            if k in _DEFAULTS and k not in EXECUTION_PARAMS and v is not None}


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
        raise CommandError("--t, --rho and --kernel-distance apply to the belkin operators, "
                           "not cotangent")
    if "distance" in operator and params["laplacian"] != "belkin-geodesic":
        raise CommandError("--kernel-distance applies to belkin-geodesic only")
    return params


def settings_from_args(args: argparse.Namespace) -> SpectrumSettings:
    """The spectrum settings of the classifier the options describe."""
    return RMVMClassifier(**_classifier_params(args)).spectrum_settings()


def classifier_from_args(args: argparse.Namespace) -> RMVMClassifier:
    """The classifier the options describe (``--preset`` under the options given), on
    :func:`backend_of`."""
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
    return not args.no_progress and not args.json and sys.stderr.isatty()


def out(text: str) -> None:
    sys.stdout.write(text)


def out_json(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def configure_logging(level: int) -> None:
    lvl = logging.WARNING if level == 0 else logging.INFO if level == 1 else (
        logging.DEBUG if level >= 2 else logging.ERROR)
    logging.basicConfig(level=lvl, format="rmvm: %(levelname)s: %(message)s", force=True)


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def augment_args(p: argparse.ArgumentParser) -> None:
    """``--augment-copies N`` and ``--augment NAME`` (training copies for partial meshes)."""
    p.add_argument("--augment-copies", type=_non_negative, default=0, metavar="N",
                   help="train also on N cut copies of every training mesh (a transform at "
                   "seeded random strengths 1-5, see --augment), as eigenvalue-only centres "
                   "of --eigen-model mixture: for partial test meshes (default 0)")
    p.add_argument("--augment", default="partiality", metavar="NAME",
                   help="transformation of the --augment-copies (default partiality)")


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
