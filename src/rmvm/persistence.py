"""Saving and loading fitted classifiers without pickle.

A model file is an ``.npz`` container (:mod:`rmvm._npzio`) holding, per class ``i``, the
arrays ``c{i}.values``, ``c{i}.mass``, ``c{i}.order``, ``c{i}.vertices`` (the centroid),
``c{i}.mu``, ``c{i}.sigma`` (log-normal model) and ``c{i}.train_distances``, plus one JSON
record: the format name and version (:data:`FORMAT_VERSION`, the only one read), the package
version that wrote it, the estimator parameters, the spectrum settings, and per class its
label, Gamma parameters and fitting diagnostics. Loading checks every piece and raises
:class:`rmvm.ModelFileError` naming the file and what is wrong.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from rmvm._errors import ModelFileError
from rmvm._npzio import NotNpzError, read_npz, write_npz_atomic
from rmvm._version import __version__
from rmvm.classifier import EXECUTION_PARAMS, RMVMClassifier
from rmvm.matching import Embedding
from rmvm.model import ClassModel
from rmvm.stats import (
    DamageMixtureFit,
    EigenFit,
    GammaFit,
    LogNormalFit,
    MixtureLogNormalFit,
    PooledLogNormalFit,
)
from rmvm.weighting import WeightChoice

logger = logging.getLogger(__name__)

FORMAT_NAME = "rmvm-model"
#: The one format this version reads and writes; a file of any other version is refused
#: (0.x keeps no readers of older layouts: refit the model). 5: per-class ``vertices``
#: (the mesh vertex of each centroid row), matcher parameters ``n_refine``/``refine_iter``.
#: 7: parameter ``fill_holes`` (a version-6 file's spectra were computed without it).
#: 8: ``vector_weight`` may be ``"auto"``; the weight used (``vector_weight_``) is stored.
#: 9: the training meshes' topologies (``topologies_``) and largest roughness
#: (``roughness_``), which cap the weight of a mesh unlike them.
FORMAT_VERSION = 9


def save_model(classifier: RMVMClassifier, path: str | os.PathLike) -> Path:
    """Write a fitted classifier to ``path`` (atomically).

    Returns
    -------
    pathlib.Path
    """
    if not hasattr(classifier, "models_"):
        raise ValueError("the classifier is not fitted; call fit before save_model")
    arrays: dict[str, np.ndarray] = {}
    classes = []
    for i, m in enumerate(classifier.models_):
        arrays[f"c{i}.values"] = m.centroid.values
        arrays[f"c{i}.mass"] = m.centroid.mass
        arrays[f"c{i}.order"] = m.centroid.order
        arrays[f"c{i}.vertices"] = m.centroid.vertices
        arrays[f"c{i}.mu"] = m.eigen.mu
        arrays[f"c{i}.sigma"] = m.eigen.sigma
        if isinstance(m.eigen, PooledLogNormalFit | MixtureLogNormalFit | DamageMixtureFit):
            arrays[f"c{i}.cov"] = m.eigen.cov
        if isinstance(m.eigen, MixtureLogNormalFit):
            arrays[f"c{i}.centres"] = m.eigen.centres
        if isinstance(m.eigen, DamageMixtureFit):
            if i == 0:  # shared by the classes: stored once
                arrays["damage.displacements"] = m.eigen.displacements
        arrays[f"c{i}.train_distances"] = m.train_distances
        classes.append({
            "label": m.label, "faces_digest": m.faces_digest,
            "gamma_shape": m.gamma.shape, "gamma_scale": m.gamma.scale,
            "gamma_n": m.gamma.n_samples, "gamma_steps": m.gamma.newton_steps,
            "n_iter": m.n_iter, "converged": bool(m.converged),
            **({"eigen_shrinkage": m.eigen.shrinkage}
               if isinstance(m.eigen, PooledLogNormalFit | MixtureLogNormalFit
                             | DamageMixtureFit) else {}),
            **({"eigen_pooling": m.eigen.pooling}
               if isinstance(m.eigen, PooledLogNormalFit | DamageMixtureFit) else {}),
            **({"damage_bandwidth": m.eigen.bandwidth, "damage_weight": m.eigen.weight}
               if isinstance(m.eigen, DamageMixtureFit) else {}),
        })
    meta = {
        "format": FORMAT_NAME, "rmvm_version": __version__,
        "format_version": FORMAT_VERSION,
        "params": {k: v for k, v in classifier.get_params().items()
                   if k not in EXECUTION_PARAMS
                   # unset, it is left out: files stay readable by readers that predate it
                   and not (k in ("laplacian_params", "max_vertices") and v is None)},
        "spectrum_settings": classifier.spectrum_settings_,
        "log_prior": [float(v) for v in classifier.log_prior_], "classes": classes,
        "vector_weight": float(classifier.vector_weight_),
        "topologies": [None if t is None else list(t)
                       for t in getattr(classifier, "topologies_", [None])],
        "roughness": getattr(classifier, "roughness_", None),
    }
    return write_npz_atomic(path, arrays, meta)


def load_model(path: str | os.PathLike) -> RMVMClassifier:
    """Read a classifier written by :func:`save_model`.

    Raises
    ------
    ModelFileError
        Missing, truncated, corrupt or tampered file, another format, or another format
        version than :data:`FORMAT_VERSION` (a file written by another rmvm version: refit).
    """
    where = str(path)
    try:
        arrays, meta = read_npz(path)
    except FileNotFoundError:
        raise ModelFileError(f"{where}: no such model file") from None
    except NotNpzError as exc:
        raise ModelFileError(f"{where}: not an rmvm model file ({exc})") from None
    except ValueError as exc:
        raise ModelFileError(f"{where}: not a readable rmvm model ({exc})") from None
    if meta.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{where}: not an rmvm model file (format {meta.get('format')!r})")
    version = meta.get("format_version")
    if type(version) is not int or version != FORMAT_VERSION:
        raise ModelFileError(f"{where}: {_version_mismatch(version, meta.get('rmvm_version'))}")
    try:
        clf = RMVMClassifier(**meta["params"])
        models = [_class_from_record(i, rec, arrays) for i, rec in enumerate(meta["classes"])]
        clf.models_ = models
        clf.classes_ = np.array([m.label for m in models])
        clf.spectrum_settings_ = dict(meta["spectrum_settings"])
        clf.log_prior_ = np.asarray(meta["log_prior"], dtype=np.float64)
        weight = float(meta["vector_weight"])
        clf.weight_choice_ = (WeightChoice(weight, (weight,), np.zeros(0), 0, 0)
                              if clf.vector_weight == "auto" and clf.terms == "both" else None)
        clf.topologies_ = [None if t is None else (int(t[0]), bool(t[1]),
                                                   None if t[2] is None else int(t[2]))
                           for t in meta["topologies"]]
        clf.roughness_ = None if meta["roughness"] is None else float(meta["roughness"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{where}: model file is incomplete or inconsistent ({exc})") from None
    if len(clf.log_prior_) != len(models) or not models:
        raise ModelFileError(f"{where}: model file is inconsistent (class count)")
    logger.debug("loaded %s: %d classes, written by rmvm %s", where, len(models),
                 meta.get("rmvm_version"))
    return clf


def _version_mismatch(version: object, writer: object) -> str:
    """Why a file of format ``version``, written by rmvm ``writer``, is refused, and what
    the user can do: refit with this rmvm, or (a newer format) upgrade to read it."""
    by = f"rmvm {writer}" if isinstance(writer, str) else "an unknown rmvm version"
    head = (f"model format version {version!r} is not supported by rmvm {__version__} "
            f"(it reads format {FORMAT_VERSION} only): the file was written by {by}")
    if type(version) is int and version > FORMAT_VERSION:
        return (f"{head}, which is newer; upgrade rmvm to read it, or refit the model with "
                "this one (rmvm fit ...)")
    return f"{head}; refit the model with this one (rmvm fit ...)"


def _class_from_record(i: int, rec: dict, arrays: dict[str, np.ndarray]) -> ClassModel:
    get = lambda name: arrays[f"c{i}.{name}"]  # noqa: E731
    values, weights, order = get("values"), get("mass"), get("order")
    vertices = get("vertices")
    mu, sigma = get("mu"), get("sigma")
    p = mu.shape[0]
    if values.ndim != 2 or weights.shape != (values.shape[0],) or sigma.shape != (p,):
        raise ValueError(f"class {i}: array shapes disagree")
    if values.shape[1] != p:
        raise ValueError(f"class {i}: centroid has {values.shape[1]} columns, model {p}")
    if order.size and (order.min() < 0 or order.max() >= values.shape[0]):
        raise ValueError(f"class {i}: sample order out of range")
    if vertices.shape != (values.shape[0],) or vertices.dtype.kind not in "iu" \
            or (vertices.size and vertices.min() < 0):
        raise ValueError(f"class {i}: centroid vertex ids are not {values.shape[0]} "
                         "non-negative integers")
    for name, arr in (("values", values), ("mass", weights), ("mu", mu), ("sigma", sigma)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"class {i}: non-finite {name}")
    if np.any(sigma <= 0) or np.any(weights <= 0):
        raise ValueError(f"class {i}: non-positive sigma or mass")
    eigen: EigenFit
    if f"c{i}.cov" in arrays:
        cov = get("cov").astype(np.float64)
        if cov.shape != (p, p) or not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T):
            raise ValueError(f"class {i}: eigenvalue covariance is not a finite symmetric "
                             f"{p} x {p} matrix")
        if np.linalg.eigvalsh(cov).min() <= 0:
            raise ValueError(f"class {i}: eigenvalue covariance is not positive definite")
        shrinkage = float(rec.get("eigen_shrinkage", 0.0))
        pooling = float(rec.get("eigen_pooling", 1.0))
        if f"c{i}.centres" in arrays:
            centres = get("centres").astype(np.float64)
            if centres.ndim != 2 or centres.shape[1] != p or centres.shape[0] == 0 \
                    or not np.all(np.isfinite(centres)):
                raise ValueError(f"class {i}: mixture centres are not a finite (n, {p}) array")
            eigen = MixtureLogNormalFit(centres, cov, shrinkage)
        elif "damage_bandwidth" in rec:
            disp = arrays["damage.displacements"].astype(np.float64)
            if disp.ndim != 2 or disp.shape[1] != p or not np.all(np.isfinite(disp)):
                raise ValueError(f"damage displacements are not a finite (n, {p}) array")
            disp.setflags(write=False)
            eigen = DamageMixtureFit(mu.astype(np.float64), disp, cov,
                                     float(rec["damage_bandwidth"]),
                                     float(rec["damage_weight"]), shrinkage, pooling)
        else:
            eigen = PooledLogNormalFit(mu.astype(np.float64), cov, shrinkage, pooling)
    else:
        eigen = LogNormalFit(mu.astype(np.float64), sigma.astype(np.float64))
    shape, scale = float(rec["gamma_shape"]), float(rec["gamma_scale"])
    if not (shape > 0 and scale > 0):
        raise ValueError(f"class {i}: non-positive Gamma parameters")
    return ClassModel(
        label=str(rec["label"]),
        centroid=Embedding(values.astype(np.float64), weights.astype(np.float64),
                           order.astype(np.int64), vertices.astype(np.int64)),
        faces_digest=str(rec["faces_digest"]),
        eigen=eigen,
        gamma=GammaFit(shape, scale, int(rec["gamma_n"]), int(rec["gamma_steps"])),
        train_distances=get("train_distances").astype(np.float64),
        n_iter=int(rec["n_iter"]), converged=bool(rec["converged"]),
    )
