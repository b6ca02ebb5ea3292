"""What ``rmvm evaluate`` does, as one library call.

:func:`run_evaluation` runs the k-fold (or few-shot) protocol of
:mod:`rmvm.evaluation.protocol` on one collection: the clean spectra, the augmentation
copies of the training meshes (:mod:`rmvm.evaluation.augment`), the transformed test sets
(:mod:`rmvm.evaluation.testsets`), every method on the same folds, and the mesh-as-query
retrieval (:mod:`rmvm.evaluation.retrieval`). :func:`run_cross_collection` trains on one
collection and tests on another. Both return an :class:`EvaluationRun`;
:func:`rmvm.evaluation.run_report.write_run_report` turns one into the report.

The k-fold run also keeps one fitted model (:class:`ExampleModel`): the RMVM classifier
of the fold that tested the report's example mesh, so that the report can explain that
mesh (:func:`rmvm.explain`) with the very model that scored it, without another fit.

Errors the caller can act on are :class:`~rmvm.evaluation.errors.EvaluationError` (a
``ValueError``); a ``check`` callable (:data:`rmvm.evaluation.testsets.BatchCheck`)
decides what a failed mesh does (default: a logged warning, fatal with ``strict``).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import logging
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmvm.batch import BatchResult
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.damage import DamageSettings, damage_profiles
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation.augment import Augmentation, augment_copies
from rmvm.evaluation.errors import AugmentationError, EvaluationError
from rmvm.evaluation.methods import Method, RMVMMethod
from rmvm.evaluation.protocol import (
    EvaluationResult,
    FoldFit,
    compare_test_sets,
    evaluate_split,
)
from rmvm.evaluation.registry import make_methods
from rmvm.evaluation.retrieval import cross_collection_retrieval, has_descriptors, mesh_as_query
from rmvm.evaluation.testsets import (
    BatchCheck,
    check_batch,
    compute_batch,
    failure_rows,
    transformed_test_sets,
)
from rmvm.parallel import Backend
from rmvm.spectrum import Spectrum, SpectrumSettings
from rmvm.transforms import transform_specs

__all__ = ["CLEAN", "EvaluationRun", "ExampleModel", "example_members",
           "run_cross_collection", "run_evaluation"]

logger = logging.getLogger(__name__)

#: Name of the untransformed test set.
CLEAN = "clean"


@dataclass(frozen=True, eq=False)
class ExampleModel:
    """The fitted RMVM classifier of the fold that tested the report's example mesh.

    The example mesh is the first mesh of :func:`example_members` that the first repeat
    tests (in k-fold, every mesh is tested once per repeat: the first mesh of the first
    class, mesh A of the report's correspondence figure). The classifier is the first RMVM
    method's with an eigenvector term (``terms`` ``"both"`` or ``"eigenvectors"``), as
    fitted on that fold's training meshes: it never saw the mesh.

    Attributes
    ----------
    index : int
        The mesh, an index into :attr:`EvaluationRun.spectra` (``labels``, ``paths``).
    method : str
        The method's display name.
    repeat, fold, n_folds : int
        0-based repeat and fold, and the folds per repeat (0: few-shot).
    classifier : RMVMClassifier
        Fitted (``cascade=None``, as the evaluation scores).
    """

    index: int
    method: str
    repeat: int
    fold: int
    n_folds: int
    classifier: RMVMClassifier


def example_members(labels: Sequence[str]) -> np.ndarray:
    """Indices of the meshes of the first class (labels sorted as strings), ascending: the
    meshes the report's examples are drawn from.

    Parameters
    ----------
    labels : sequence of str, length n_meshes

    Returns
    -------
    numpy.ndarray, shape (n_members,), int64
        Empty for no labels.
    """
    y = np.asarray([str(v) for v in labels])
    if y.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(y == sorted(set(y))[0]).astype(np.int64)


@dataclass
class EvaluationRun:
    """Everything one evaluation produced.

    Attributes
    ----------
    name : str
        What was evaluated (the dataset, or ``"train A / test B"``).
    results : dict of str to dict of str to EvaluationResult
        ``results[test_set][method]``; :data:`CLEAN` first, then the transformed test sets.
    retrieval : dict of str to dict of str to dict
        Mesh-as-query measures (``nn``, ``ft``, ``st``, ``dcg``, ``map``) by test set and
        method; empty dicts in the few-shot protocol (training meshes are never tested).
    batches : list of BatchResult
        The spectra computed: the collection (cross-collection: training, then test), then
        each transformed test set; augmentation copies are not included.
    failures : list of dict
        ``{"path", "reason"}`` of every failed mesh (``"transform"`` added for a
        transformed copy).
    wall_seconds : float
    spectra, labels, paths : lists
        The usable meshes the methods were trained on (cross-collection: the training
        collection's): what the report's examples are drawn from.
    dataset : Dataset or None
        The usable meshes of the collection (for correspondence curves); ``None`` for a
        cross-collection run.
    folds, repeats, seed, train_per_class
        The protocol as asked (``None`` for a cross-collection run).
    damage : dict
        What the damage profiles of ``eigen_model="damage"`` cost (:mod:`rmvm.damage`):
        ``n_meshes``, ``n_copies`` (per mesh), ``seconds`` (cached profiles cost only the
        look-up); empty when no method used them.
    example_model : ExampleModel or None
        The fold model that tested the report's example mesh; ``None`` for a
        cross-collection run and without an RMVM method that has an eigenvector term.
    """

    name: str
    results: dict[str, dict[str, EvaluationResult]]
    retrieval: dict[str, dict[str, dict]]
    batches: list[BatchResult]
    failures: list[dict]
    wall_seconds: float
    spectra: list[Spectrum]
    labels: list[str]
    paths: list[Path]
    dataset: Dataset | None = None
    folds: int | None = None
    repeats: int | None = None
    seed: int | None = None
    train_per_class: int | None = None
    damage: dict = dataclasses.field(default_factory=dict)
    example_model: ExampleModel | None = None

    @property
    def test_sets(self) -> list[str]:
        """Names of the test sets, :data:`CLEAN` first."""
        return list(self.results)

    @property
    def methods(self) -> list[str]:
        """Names of the methods, in the order they were given."""
        return list(next(iter(self.results.values())))

    @property
    def n_meshes(self) -> int:
        """Spectra that could be used, over all batches."""
        return sum(len(b.ok) for b in self.batches)

    @property
    def n_cached(self) -> int:
        """Spectra read from the cache, over all batches."""
        return sum(b.n_cached for b in self.batches)

    def rows(self) -> list[dict]:
        """One JSON-ready row per test set and method: :meth:`EvaluationResult.to_dict` with
        ``test_set`` and ``retrieval`` added."""
        return [{"test_set": t, **res.to_dict(), "retrieval": self.retrieval[t].get(m, {})}
                for t, by_method in self.results.items() for m, res in by_method.items()]


def run_evaluation(
    dataset: Dataset | str | Path,
    *,
    methods: Mapping[str, Method] | Iterable[str] = ("rmvm",),
    params: Mapping[str, object] | None = None,
    transforms: Iterable[str] = (),
    folds: int = 10,
    repeats: int = 1,
    seed: int = 0,
    train_per_class: int | None = None,
    augment: Augmentation | None = None,
    scores: str | None = None,
    settings: SpectrumSettings | None = None,
    cache: SpectrumCache | None = None,
    backend: Backend | None = None,
    progress: bool = False,
    strict: bool = False,
    check: BatchCheck | None = None,
    name: str | None = None,
) -> EvaluationRun:
    """Evaluate methods on one collection with the paper's protocol (``rmvm evaluate``).

    Parameters
    ----------
    dataset : Dataset, or path of a manifest or class folder
    methods : mapping of str to Method, or iterable of str
        Unfitted methods by display name (copied, never changed), or registered names
        (:func:`rmvm.evaluation.registry.make_methods` with ``params``).
    params : mapping, optional
        :class:`~rmvm.classifier.RMVMClassifier` parameters of methods given by name.
    transforms : iterable of str
        Transformed test sets besides the clean one, as
        :func:`rmvm.transforms.transform_specs` reads them (``"noise:1-3"``);
        each copy is made with transform seed ``seed``. Training stays on clean meshes.
    folds, repeats, seed, train_per_class
        The protocol (:func:`rmvm.evaluation.protocol.compare_test_sets`).
    augment : Augmentation, optional
        Copies of every training mesh for the RMVM methods (they need
        ``eigen_model="mixture"``), drawn with ``seed``.
    scores : {"density", "posterior"}, optional
        What the RMVM methods rank by (default: as the methods have it).
    settings : dict, optional
        Spectrum settings (default: ``SpectrumSettings()``).
    cache, backend, progress
        For the spectra (:func:`rmvm.evaluation.testsets.compute_batch`).
    strict : bool
        Any failed mesh is fatal (with the default ``check``).
    check : callable, optional
        ``check(batch, paths, allow_empty)`` after every batch of spectra (default:
        :func:`rmvm.evaluation.testsets.check_batch` with ``strict``).
    name : str, optional
        Default: ``str(dataset)`` for a path, the dataset's root for a :class:`Dataset`.

    Returns
    -------
    EvaluationRun

    Raises
    ------
    EvaluationError
        A bad transform spec, a collection the protocol cannot split, a failed mesh under
        ``strict``, no usable mesh. :class:`~rmvm.evaluation.errors.AugmentationError` for
        augmentation copies with an RMVM method that is not ``eigen_model="mixture"`` or an
        unknown ``augment.transform``.
    """
    start = time.perf_counter()
    ds = _as_dataset(dataset)
    load = _loader(settings, cache, backend, progress, check, strict)
    methods = _prepared(methods, params, scores)
    batch = load(ds.paths, None, False)
    ok = batch.ok
    spectra, labels = _usable(batch, ds)
    ok_paths = [ds.paths[i] for i in ok]
    if augment is not None and augment.n_copies > 0:
        if any(_eigen_model(m) != "mixture" for m in methods.values()
               if isinstance(m, RMVMMethod)):
            raise AugmentationError("augmentation copies need eigen_model='mixture'",
                                    reason="eigen_model")
        copies = augment_copies(ds.paths, ok, n_copies=augment.n_copies,
                                transform=augment.transform, seed=seed,
                                compute=lambda paths, hook: load(paths, hook, True))
        for m in methods.values():
            if isinstance(m, RMVMMethod):
                m.augment = copies
    damage = _attach_damage(methods, ok_paths, settings, cache, backend, progress)
    try:
        specs = transform_specs(transforms)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    transformed = transformed_test_sets(ok_paths, specs, seed=seed,
                                        compute=lambda paths, hook: load(paths, hook, True))
    test_sets: dict[str, Sequence[Spectrum | None]] = {CLEAN: spectra}
    test_sets.update((spec, tb.spectra) for spec, tb in transformed)
    keeper = _ExampleKeeper(example_members(labels), methods)
    try:
        results = compare_test_sets(spectra, labels, methods, test_sets, n_folds=folds,
                                    n_repeats=repeats, seed=seed, progress=progress,
                                    train_per_class=train_per_class, on_fit=keeper)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    if train_per_class is not None:  # training meshes are never tested: no mesh-as-query
        retrieval: dict[str, dict[str, dict]] = {t: {} for t in results}
    else:
        fitted = {m: method.clone().fit(spectra, labels) for m, method in methods.items()
                  if has_descriptors(method)}  # one fit per descriptor method for all sets
        retrieval = {
            t: {m: mesh_as_query(methods[m], res, results[CLEAN][m], spectra, test_sets[t],
                                 labels, fitted=fitted.get(m))
                for m, res in by_method.items()}
            for t, by_method in results.items()}
    failures = failure_rows(batch, ds.paths) + [
        {**row, "transform": spec} for spec, tb in transformed
        for row in failure_rows(tb, ok_paths)]
    return EvaluationRun(
        name=name if name is not None else _name(dataset), results=results,
        retrieval=retrieval, batches=[batch, *(tb for _, tb in transformed)],
        failures=failures, wall_seconds=time.perf_counter() - start, spectra=spectra,
        labels=labels, paths=ok_paths, dataset=ds.subset(ok), folds=folds, repeats=repeats,
        seed=seed, train_per_class=train_per_class, damage=damage,
        example_model=keeper.kept)


def run_cross_collection(
    train: Dataset | str | Path,
    test: Dataset | str | Path,
    *,
    methods: Mapping[str, Method] | Iterable[str] = ("rmvm",),
    params: Mapping[str, object] | None = None,
    scores: str | None = None,
    settings: SpectrumSettings | None = None,
    cache: SpectrumCache | None = None,
    backend: Backend | None = None,
    progress: bool = False,
    strict: bool = False,
    check: BatchCheck | None = None,
    name: str | None = None,
) -> EvaluationRun:
    """Train on one collection, test on another (``rmvm evaluate --train A --test B``).

    Parameters are those of :func:`run_evaluation`; every class model of ``train`` ranks
    all meshes of ``test`` (:func:`rmvm.evaluation.protocol.evaluate_split`) and each test
    mesh queries the training meshes
    (:func:`rmvm.evaluation.retrieval.cross_collection_retrieval`).

    Returns
    -------
    EvaluationRun
        One test set, :data:`CLEAN`; ``spectra``/``labels``/``paths`` are the training
        collection's usable meshes, ``dataset`` is ``None``.

    Raises
    ------
    ValueError
        Test labels that the training collection lacks.
    EvaluationError
        A failed mesh under ``strict``, a collection without a usable mesh.
    """
    start = time.perf_counter()
    train_ds, test_ds = _as_dataset(train), _as_dataset(test)
    load = _loader(settings, cache, backend, progress, check, strict)
    methods = _prepared(methods, params, scores)
    train_b = load(train_ds.paths, None, False)
    test_b = load(test_ds.paths, None, False)
    train_x, train_y = _usable(train_b, train_ds)
    test_x, test_y = _usable(test_b, test_ds)
    results = {CLEAN: evaluate_split(train_x, train_y, test_x, test_y, methods)}
    retrieval = {CLEAN: cross_collection_retrieval(results[CLEAN], methods, train_x, train_y,
                                                   test_x, test_y)}
    return EvaluationRun(
        name=name if name is not None else f"train {_name(train)} / test {_name(test)}",
        results=results, retrieval=retrieval, batches=[train_b, test_b],
        failures=failure_rows(train_b, train_ds.paths) + failure_rows(test_b, test_ds.paths),
        wall_seconds=time.perf_counter() - start, spectra=train_x, labels=train_y,
        paths=[train_ds.paths[i] for i in train_b.ok])


class _ExampleKeeper:
    """The ``on_fit`` of :func:`compare_test_sets` that keeps :class:`ExampleModel`.

    Of the first repeat's fits of the chosen method, it keeps the one whose fold tests the
    lowest-index mesh of ``members``; one classifier is held at a time.
    """

    def __init__(self, members: np.ndarray, methods: Mapping[str, Method]) -> None:
        self.members = members
        self.method = next((name for name, m in methods.items() if _explains(m)), None)
        self.kept: ExampleModel | None = None

    def __call__(self, fit: FoldFit) -> None:
        if fit.repeat != 0 or fit.method != self.method or \
                not isinstance(fit.fitted, RMVMMethod):
            return
        tested = np.intersect1d(self.members, fit.test)
        if tested.size and (self.kept is None or int(tested[0]) < self.kept.index):
            self.kept = ExampleModel(int(tested[0]), fit.method, fit.repeat, fit.fold,
                                     fit.n_folds, fit.fitted.classifier_)


def _explains(method: Method) -> bool:
    """An RMVM method with an eigenvector term (:func:`rmvm.explain` needs a centroid)."""
    return (isinstance(method, RMVMMethod)
            and method.params.get("terms", "both") != "eigenvalues")


def _as_dataset(dataset: Dataset | str | Path) -> Dataset:
    return dataset if isinstance(dataset, Dataset) else load_dataset(dataset)


def _name(dataset: Dataset | str | Path) -> str:
    return str(dataset.root if isinstance(dataset, Dataset) else dataset)


def _usable(batch: BatchResult, dataset: Dataset) -> tuple[list[Spectrum], list[str]]:
    """Spectra and labels of the meshes that did not fail."""
    spectra = [s for i in batch.ok if (s := batch.spectra[i]) is not None]  # all of them
    return spectra, [dataset.labels[i] for i in batch.ok]


def _loader(settings: SpectrumSettings | None, cache: SpectrumCache | None, backend: Backend | None,
            progress: bool, check: BatchCheck | None, strict: bool):
    """``load(paths, mesh_hook, allow_empty) -> BatchResult``: spectra, then ``check``."""
    settings = SpectrumSettings() if settings is None else settings
    check = functools.partial(check_batch, strict=strict) if check is None else check

    def load(paths: Sequence[Path], mesh_hook, allow_empty: bool) -> BatchResult:
        batch = compute_batch(paths, settings, cache=cache, backend=backend,
                              progress=progress, mesh_hook=mesh_hook)
        check(batch, paths, allow_empty)
        return batch

    return load


def _prepared(methods: Mapping[str, Method] | Iterable[str],
              params: Mapping[str, object] | None, scores: str | None) -> dict[str, Method]:
    """Fresh copies of the methods (made from names with ``params``), with ``scores``."""
    if isinstance(methods, Mapping):
        made = {n: m.clone() for n, m in methods.items()}
    else:
        made = make_methods(methods, **dict(params or {}))
    if scores is not None:
        made = {n: RMVMMethod(**{**m.get_params(), "scores": scores})
                if isinstance(m, RMVMMethod) else m for n, m in made.items()}
    return made


def _attach_damage(methods: Mapping[str, Method], paths: Sequence[Path],
                   settings: SpectrumSettings | None, cache: SpectrumCache | None,
                   backend: Backend | None, progress: bool) -> dict:
    """Damage profiles of ``paths`` for the RMVM methods of ``eigen_model="damage"``, made
    once per distinct setting (cached like the spectra) and given to each method; returns
    their cost (:attr:`EvaluationRun.damage`)."""
    settings = SpectrumSettings() if settings is None else settings
    made: dict[DamageSettings, dict[str, np.ndarray]] = {}
    cost = {"n_meshes": 0, "n_copies": 0, "seconds": 0.0}
    for method in methods.values():
        if not isinstance(method, RMVMMethod) or _eigen_model(method) != "damage" \
                or method.damage is not None:
            continue
        how = RMVMClassifier(**method.params).damage_settings()
        if how not in made:
            start = time.perf_counter()
            profiles = damage_profiles(paths, settings, how, cache=cache, backend=backend,
                                       progress=progress)
            made[how] = {str(p): prof for p, prof in zip(paths, profiles, strict=True)
                         if prof is not None}
            seconds = time.perf_counter() - start
            logger.info("damage profiles of %d meshes (%d copies each) in %.1f s",
                        len(made[how]), how.n_copies, seconds)
            cost = {"n_meshes": cost["n_meshes"] + len(made[how]),
                    "n_copies": max(int(cost["n_copies"]), how.n_copies),
                    "seconds": float(cost["seconds"]) + seconds}
        method.damage = made[how]
    return cost if made else {}


def _eigen_model(method: RMVMMethod) -> str:
    default = inspect.signature(RMVMClassifier).parameters["eigen_model"].default
    return str(method.params.get("eigen_model", default))
