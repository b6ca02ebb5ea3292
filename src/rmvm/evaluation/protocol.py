"""The paper's protocol: stratified k-fold, class model as query, repeated with seeds
(docs/method.md §5.1; the few-shot variant is §5.3, the cross-collection one §5.4).

For each repeat (seed ``seed + r``) the meshes of every class are shuffled and split into
``n_folds`` nearly equal parts (``numpy.array_split``); fold ``f`` trains each class model on
the other parts and tests on part ``f`` of every class. Each class model then ranks all test
meshes of the fold by its score (``log p(M | S)`` for RMVM) and its average precision is
recorded (a query with no positive in the fold, which happens when a class has fewer meshes
than folds, is skipped). mAP is the mean over repeats of each repeat's mean AP over all its
queries (all its folds); accuracy is the share of test meshes whose best score is their own
class. Standard deviations are over repeats. Every method compared in one call sees the
same folds.

Test meshes may differ from the training ones (``test_spectra``): the spectra of
transformed copies (noise, partiality...), so training uses clean meshes and testing the
transformed ones, fold by fold.

Each mesh is tested exactly once per repeat, so the protocol also yields *out-of-fold*
scores ``(n_meshes, n_classes)`` per repeat, from models that never saw the mesh: the
mesh-as-query retrieval of :mod:`rmvm.evaluation.retrieval` is computed from them for
methods without a descriptor.

A caller that needs a fold's fitted method after the protocol (the report explains one
test mesh with the model that tested it) passes ``on_fit`` to :func:`compare_test_sets`: it
is called with a :class:`FoldFit` after every fit, and what it keeps is its own business
(the protocol keeps no fitted method).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from rmvm._progress import progress_bar, progress_bars
from rmvm.classifier import RMVMClassifier
from rmvm.evaluation.methods import Method, RMVMMethod
from rmvm.evaluation.metrics import Reliability, average_precision, reliability_diagram
from rmvm.spectrum import Spectrum

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class QueryOutcome:
    """One model-as-query ranking: class ``query`` ranks a fold's test meshes.

    Attributes
    ----------
    repeat : int
    query : str
    scores : numpy.ndarray, shape (n_items,)
    relevant : numpy.ndarray of bool, shape (n_items,)
    """

    repeat: int
    query: str
    scores: np.ndarray
    relevant: np.ndarray


class RepeatRecord(TypedDict):
    """One repeat of a protocol: its seed, mAP and accuracy (percent), and query count."""

    seed: int
    map: float
    accuracy: float
    n_queries: int


@dataclass(frozen=True, eq=False)
class FoldFit:
    """One fit of the protocol: the method fitted on a fold's training meshes.

    Attributes
    ----------
    repeat : int
        0-based repeat.
    fold : int
        0-based fold of that repeat (0 in the few-shot protocol).
    n_folds : int
        Folds per repeat (0 in the few-shot protocol).
    method : str
        The method's display name.
    train, test : numpy.ndarray, shape (n_train,) and (n_test,), int64
        Indices of the fold's training and test meshes.
    fitted : Method
        The fitted method (a clone of the template).
    """

    repeat: int
    fold: int
    n_folds: int
    method: str
    train: np.ndarray
    test: np.ndarray
    fitted: Method


@dataclass
class EvaluationResult:
    """Outcome of :func:`evaluate` for one method. Percentages are in ``[0, 100]``.

    Attributes
    ----------
    map, map_std : float
        Mean average precision over all queries, and its standard deviation over repeats.
    accuracy, accuracy_std : float
        Classification accuracy, and its standard deviation over repeats.
    classes : list of str
    confusion : numpy.ndarray, shape (n_classes, n_classes), int64
        Counts summed over repeats; rows are true classes, columns predicted ones.
    ap_per_class, ap_per_class_std : numpy.ndarray, shape (n_classes,)
        Mean AP (percent) of each class model as query; standard deviation over repeats.
    per_repeat : list of RepeatRecord
        ``{"seed", "map", "accuracy", "n_queries"}`` per repeat.
    n_folds, n_repeats, seed, n_queries : int
    fit_seconds, score_seconds : float
        Time spent fitting and scoring, summed over folds.
    method : str
    queries : list of QueryOutcome
        Every ranking (for precision-recall curves).
    oof_scores : numpy.ndarray, shape (n_repeats, n_meshes, n_classes)
        Out-of-fold scores (NaN for a mesh never tested: with k-fold that cannot happen; in
        the few-shot protocol it is every training mesh of that repeat).
    reliability : Reliability or None
        Calibration of the top-class posteriors of every test mesh of every repeat
        (:func:`rmvm.evaluation.metrics.reliability_diagram`; fractions in ``[0, 1]``);
        ``None`` for a method without posteriors (:meth:`Method.probabilities`).
    vector_weights : list of float
        The weight of the eigenvector term of each fit, in fold order (repeats one after
        the other), for a method that has one (``vector_weight_``); empty otherwise.
    """

    map: float
    map_std: float
    accuracy: float
    accuracy_std: float
    classes: list[str]
    confusion: np.ndarray
    ap_per_class: np.ndarray
    per_repeat: list[RepeatRecord] = field(default_factory=list)
    n_folds: int = 10
    n_repeats: int = 1
    seed: int = 0
    n_queries: int = 0
    fit_seconds: float = 0.0
    score_seconds: float = 0.0
    method: str = "rmvm"
    ap_per_class_std: np.ndarray | None = None
    queries: list[QueryOutcome] = field(default_factory=list)
    oof_scores: np.ndarray | None = None
    reliability: Reliability | None = None
    vector_weights: list[float] = field(default_factory=list)

    @property
    def ece(self) -> float | None:
        """Expected calibration error in percent (``None`` without posteriors)."""
        if self.reliability is None or np.isnan(self.reliability.ece):
            return None
        return 100.0 * self.reliability.ece

    def to_dict(self) -> dict:
        """JSON-serialisable form (plain numbers and lists; no per-query arrays)."""
        std = self.ap_per_class_std if self.ap_per_class_std is not None else \
            np.zeros(len(self.classes))
        return {
            "method": self.method, "map": self.map, "map_std": self.map_std,
            "accuracy": self.accuracy, "accuracy_std": self.accuracy_std,
            "classes": list(self.classes), "confusion": self.confusion.tolist(),
            "ap_per_class": dict(zip(self.classes, map(float, self.ap_per_class), strict=True)),
            "ap_per_class_std": dict(zip(self.classes, map(float, std), strict=True)),
            "per_repeat": self.per_repeat, "n_folds": self.n_folds,
            "n_repeats": self.n_repeats, "seed": self.seed, "n_queries": self.n_queries,
            "fit_seconds": self.fit_seconds, "score_seconds": self.score_seconds,
            "ece": self.ece, "vector_weights": list(self.vector_weights),
            "reliability": None if self.reliability is None else {
                k: v for k, v in self.reliability.to_dict().items() if k != "ece"},
        }


def kfold_splits(
    labels: Sequence[str], n_folds: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stratified folds: per class, a random permutation split into ``n_folds`` parts.

    Returns
    -------
    list of (train_indices, test_indices)
        ``n_folds`` pairs of sorted int64 arrays partitioning ``range(len(labels))``.
    """
    if n_folds < 2:
        raise ValueError(f"n_folds must be at least 2, got {n_folds}")
    y = np.asarray([str(v) for v in labels])
    parts: list[list[np.ndarray]] = [[] for _ in range(n_folds)]
    for label in np.unique(y):
        members = rng.permutation(np.flatnonzero(y == label))
        for f, chunk in enumerate(np.array_split(members, n_folds)):
            parts[f].append(chunk)
    everything = np.arange(len(y))
    out = []
    for f in range(n_folds):
        test = np.sort(np.concatenate(parts[f])).astype(np.int64)
        out.append((np.setdiff1d(everything, test).astype(np.int64), test))
    return out


def few_shot_split(
    labels: Sequence[str], train_per_class: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``train_per_class`` random training meshes per class; all the others are tested.

    Returns
    -------
    (train_indices, test_indices)
        Sorted int64 arrays partitioning ``range(len(labels))``.

    Raises
    ------
    ValueError
        When a class has no more than ``train_per_class`` meshes (nothing left to test).
    """
    if train_per_class < 1:
        raise ValueError(f"train_per_class must be at least 1, got {train_per_class}")
    y = np.asarray([str(v) for v in labels])
    train = []
    for label in np.unique(y):
        members = np.flatnonzero(y == label)
        if members.size <= train_per_class:
            raise ValueError(f"class {str(label)!r} has {members.size} meshes: not enough to "
                             f"train on {train_per_class} and test the others")
        train.append(rng.choice(members, size=train_per_class, replace=False))
    train_idx = np.sort(np.concatenate(train)).astype(np.int64)
    return train_idx, np.setdiff1d(np.arange(len(y)), train_idx).astype(np.int64)


def evaluate(
    spectra: Sequence[Spectrum],
    labels: Sequence[str],
    *,
    classifier: RMVMClassifier | None = None,
    n_folds: int = 10,
    n_repeats: int = 1,
    seed: int = 0,
    progress: bool = False,
    test_spectra: Sequence[Spectrum] | None = None,
    train_per_class: int | None = None,
    damage: Sequence[np.ndarray | None] | None = None,
) -> EvaluationResult:
    """Run the k-fold protocol (docs/method.md §5.1) for one RMVM classifier.

    Parameters
    ----------
    spectra : sequence of Spectrum
    labels : sequence of str
    classifier : RMVMClassifier, optional
        Unfitted template (its parameters are used per fold); defaults to
        ``RMVMClassifier()``.
    n_folds : int
        Folds per class (default 10, the paper's). Classes with fewer meshes than folds
        get empty test parts in some folds (logged).
    n_repeats : int
        Repeats with seeds ``seed, seed + 1, ...``.
    seed : int
    progress : bool
        Progress bar on standard error, one step per fold.
    test_spectra : sequence of Spectrum, optional
        What is tested in place of ``spectra[i]`` (e.g. a transformed copy of mesh ``i``).
    train_per_class : int, optional
        Few-shot protocol instead of k-fold: each repeat trains on this many random meshes
        per class (seeded, :func:`few_shot_split`) and tests all the others; ``n_folds``
        is then ignored (reported as 0).
    damage : sequence of numpy.ndarray or None, optional
        The damage profile of each mesh (:func:`rmvm.damage.damage_profiles`), for the
        default ``eigen_model="damage"``: each fold's model uses those of its training
        meshes. Without them that model falls back to the pooled one (with a warning).

    Returns
    -------
    EvaluationResult
    """
    template = classifier if classifier is not None else RMVMClassifier()
    profiles = None
    if damage is not None:
        if len(damage) != len(spectra):
            raise ValueError(f"damage has {len(damage)} profiles for {len(spectra)} spectra")
        profiles = {str(s.source): d for s, d in zip(spectra, damage, strict=True)
                    if d is not None}
    method = RMVMMethod(**template.get_params(), damage=profiles)
    return compare(spectra, labels, {method.name: method}, n_folds=n_folds,
                   n_repeats=n_repeats, seed=seed, progress=progress,
                   test_spectra=test_spectra, train_per_class=train_per_class)[method.name]


def compare(
    spectra: Sequence[Spectrum],
    labels: Sequence[str],
    methods: Mapping[str, Method],
    *,
    n_folds: int = 10,
    n_repeats: int = 1,
    seed: int = 0,
    progress: bool = False,
    test_spectra: Sequence[Spectrum] | None = None,
    train_per_class: int | None = None,
) -> dict[str, EvaluationResult]:
    """Run the k-fold protocol for several methods on the same folds.

    Parameters are those of :func:`evaluate`; ``methods`` maps a display name to an
    unfitted :class:`rmvm.evaluation.methods.Method` (cloned per fold).

    Returns
    -------
    dict of str to EvaluationResult
        In the order of ``methods``.
    """
    tests = {"": spectra if test_spectra is None else test_spectra}
    return compare_test_sets(spectra, labels, methods, tests, n_folds=n_folds,
                             n_repeats=n_repeats, seed=seed, progress=progress,
                             train_per_class=train_per_class)[""]


def compare_test_sets(
    spectra: Sequence[Spectrum],
    labels: Sequence[str],
    methods: Mapping[str, Method],
    test_sets: Mapping[str, Sequence[Spectrum | None]],
    *,
    n_folds: int = 10,
    n_repeats: int = 1,
    seed: int = 0,
    progress: bool = False,
    train_per_class: int | None = None,
    on_fit: Callable[[FoldFit], None] | None = None,
) -> dict[str, dict[str, EvaluationResult]]:
    """The k-fold protocol with several versions of the test meshes, one fit per fold.

    Each fold trains every method once on ``spectra`` and tests it on each test set
    (``test_sets[name][i]`` stands for mesh ``i``: e.g. its transformed copies at several
    strengths; ``None`` where that copy could not be made, which leaves it untested), so
    all versions are compared on the same models. ``train_per_class`` switches to the
    few-shot protocol (see :func:`evaluate`). ``on_fit``, when given, is called with a
    :class:`FoldFit` after each fit (before the fold is scored).

    Returns
    -------
    dict of str to dict of str to EvaluationResult
        ``result[test_set][method]``.
    """
    y = np.asarray([str(v) for v in labels])
    if len(y) != len(spectra):
        raise ValueError(f"{len(spectra)} spectra but {len(y)} labels")
    for name, tested in test_sets.items():
        if len(tested) != len(spectra):
            raise ValueError(f"test set {name!r} has {len(tested)} spectra, expected "
                             f"{len(spectra)}")
    classes = list(np.unique(y))
    if len(classes) < 2:
        raise ValueError("evaluation needs at least two classes")
    sizes = {c: int(np.sum(y == c)) for c in classes}
    if any(n < 2 for n in sizes.values()):
        raise ValueError("every class needs at least 2 meshes (one to train, one to test)")
    if train_per_class is not None:
        n_folds = 0
    small = [c for c, n in sizes.items() if n < n_folds]
    if small:
        logger.warning("%d classes have fewer meshes than the %d folds (%s): some folds test "
                       "none of their meshes", len(small), n_folds, ", ".join(small[:5]))
    accs = {(t, m): _Accumulator(m, classes, n_repeats, len(y))
            for t in test_sets for m in methods}
    bar = progress_bar(total=max(n_folds, 1) * n_repeats * len(methods), desc="folds",
                       unit="fold", enabled=progress)
    with bar, progress_bars(False):  # one bar: not the fits' and scorings' of every fold
        for r in range(n_repeats):
            rng = np.random.default_rng(seed + r)
            splits = (kfold_splits(labels, n_folds, rng) if train_per_class is None
                      else [few_shot_split(labels, train_per_class, rng)])
            for f, (train, test) in enumerate(splits):
                where = (f"repeat {r + 1}, " if n_repeats > 1 else "") + (
                    f"fold {f + 1} of {n_folds}" if train_per_class is None else "few-shot")
                for m, template in methods.items():
                    if test.size:
                        t0 = time.perf_counter()
                        with _logged_as(f"{m}, {where}"):
                            fitted = template.clone().fit([spectra[i] for i in train],
                                                          y[train])
                        fit_s = time.perf_counter() - t0
                        if on_fit is not None:
                            on_fit(FoldFit(r, f, n_folds, m, train, test, fitted))
                        for t, tested in test_sets.items():
                            accs[t, m].fit_s += fit_s
                            accs[t, m].score(r, fitted, tested, y, test)
                    bar.update()
            for acc in accs.values():
                acc.end_repeat(r, seed + r)
    return {t: {m: accs[t, m].result(n_folds, seed) for m in methods} for t in test_sets}


class _Prefix(logging.Filter):
    """Puts ``"<where>: "`` before the messages of a logger."""

    def __init__(self, where: str) -> None:
        super().__init__()
        self.where = where

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg = f"{self.where}: {record.msg}"
        return True


@contextmanager
def _logged_as(where: str) -> Iterator[None]:
    """Within the block, the classifier's warnings (a centroid that did not converge...)
    say which method and fold they are about."""
    target = logging.getLogger("rmvm.classifier")
    prefix = _Prefix(where)
    target.addFilter(prefix)
    try:
        yield
    finally:
        target.removeFilter(prefix)


def evaluate_split(
    train_spectra: Sequence[Spectrum],
    train_labels: Sequence[str],
    test_spectra: Sequence[Spectrum],
    test_labels: Sequence[str],
    methods: Mapping[str, Method],
) -> dict[str, EvaluationResult]:
    """Train on one collection and test on another (cross-collection protocol).

    Every class model of the training collection ranks all test meshes; test labels
    unknown to the training collection are errors. One split, so standard deviations are 0.
    """
    train_y = np.asarray([str(v) for v in train_labels])
    test_y = np.asarray([str(v) for v in test_labels])
    unknown = sorted(set(test_y) - set(train_y))
    if unknown:
        raise ValueError(f"test labels not in the training collection: {unknown[:5]}")
    classes = list(np.unique(train_y))
    both = list(train_spectra) + list(test_spectra)
    labels = np.concatenate([train_y, test_y])
    test = np.arange(len(train_y), len(labels), dtype=np.int64)
    out = {}
    for name, method in methods.items():
        acc = _Accumulator(name, classes, 1, len(labels))
        t0 = time.perf_counter()
        fitted = method.clone().fit(list(train_spectra), list(train_y))
        acc.fit_s = time.perf_counter() - t0
        acc.score(0, fitted, both, labels, test)
        acc.end_repeat(0, 0)
        res = acc.result(1, 0)
        res.oof_scores = acc.oof[:, len(train_y):]  # the test collection's rows
        out[name] = res
    return out


class _Accumulator:
    """Per-method running totals of the protocol."""

    def __init__(self, name: str, classes: list[str], n_repeats: int, n_meshes: int) -> None:
        self.name, self.classes = name, classes
        self.index = {c: k for k, c in enumerate(classes)}
        self.confusion = np.zeros((len(classes), len(classes)), dtype=np.int64)
        self.ap: list[list[list[float]]] = [[[] for _ in classes] for _ in range(n_repeats)]
        self.queries: list[QueryOutcome] = []
        self.oof = np.full((n_repeats, n_meshes, len(classes)), np.nan)
        self.per_repeat: list[RepeatRecord] = []
        self.correct = self.tested = 0
        self.fit_s = self.score_s = 0.0
        self.top: list[np.ndarray] = []  # top-class posteriors, methods that have them
        self.right: list[np.ndarray] = []
        self.weights: list[float] = []

    def score(self, r: int, method: Method, tested: Sequence[Spectrum | None],
              labels: np.ndarray, test: np.ndarray) -> None:
        """Score the fold's test meshes with a fitted method and record everything.

        Test meshes whose spectrum is missing (``None``: e.g. a transformation made the mesh
        unusable) are left out of this fold's rankings and counts.
        """
        weight = getattr(method, "vector_weight_", None)
        if weight is not None:
            self.weights.append(float(weight))
        test = np.array([i for i in test if tested[i] is not None], dtype=np.int64)
        if test.size == 0:
            return
        t1 = time.perf_counter()
        scores = method.decision_function([tested[i] for i in test])
        self.score_s += time.perf_counter() - t1
        cols = [self.index[str(c)] for c in method.classes_]
        self.oof[r][np.ix_(test, np.array(cols, dtype=np.intp))] = scores
        truth = labels[test]
        for j, c in enumerate(method.classes_):
            positives = truth == c
            if positives.any():
                ap = average_precision(positives, scores[:, j])
                self.ap[r][self.index[str(c)]].append(ap)
                self.queries.append(QueryOutcome(r, str(c), scores[:, j].copy(), positives))
        predicted = np.asarray(method.classes_)[np.argmax(scores, axis=1)]
        probs = method.probabilities(scores)
        if probs is not None:
            self.top.append(probs.max(axis=1))
            self.right.append(predicted == truth)
        for t, p in zip(truth, predicted, strict=True):
            self.confusion[self.index[t], self.index[str(p)]] += 1
        self.correct += int(np.sum(predicted == truth))
        self.tested += len(test)

    def end_repeat(self, r: int, seed: int) -> None:
        aps = [a for per_class in self.ap[r] for a in per_class]
        self.per_repeat.append({"seed": seed,
                                "map": 100.0 * float(np.mean(aps)) if aps else float("nan"),
                                "accuracy": 100.0 * self.correct / max(self.tested, 1),
                                "n_queries": len(aps)})
        self.correct = self.tested = 0

    def result(self, n_folds: int, seed: int) -> EvaluationResult:
        maps = np.array([d["map"] for d in self.per_repeat])
        accs = np.array([d["accuracy"] for d in self.per_repeat])
        per_class = np.array([[100.0 * np.mean(a) if a else np.nan for a in rep]
                              for rep in self.ap])  # (n_repeats, n_classes)
        with np.errstate(all="ignore"):
            ap_mean = np.nan_to_num(np.nanmean(per_class, axis=0))
            ap_std = np.nan_to_num(np.nanstd(per_class, axis=0))
        n_queries = sum(d["n_queries"] for d in self.per_repeat)
        return EvaluationResult(
            map=float(maps.mean()), map_std=float(maps.std()),
            accuracy=float(accs.mean()), accuracy_std=float(accs.std()),
            classes=self.classes, confusion=self.confusion, ap_per_class=ap_mean,
            per_repeat=self.per_repeat, n_folds=n_folds, n_repeats=len(self.per_repeat),
            seed=seed, n_queries=n_queries, fit_seconds=self.fit_s,
            score_seconds=self.score_s, method=self.name, ap_per_class_std=ap_std,
            queries=self.queries, oof_scores=self.oof, vector_weights=self.weights,
            reliability=reliability_diagram(np.concatenate(self.top),
                                            np.concatenate(self.right))
            if self.top else None,
        )
