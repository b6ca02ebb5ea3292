"""Spectral baselines: ShapeDNA, and global Heat / Wave Kernel Signature descriptors.

Each baseline turns a :class:`rmvm.spectrum.Spectrum` into one global descriptor vector and
classifies by the **nearest class mean**: the score of class ``c`` is minus the Euclidean
distance between the mesh's descriptor and the mean descriptor of the training meshes of
``c`` (so scores are higher for more likely classes and comparable across classes).
:meth:`~rmvm.evaluation.methods.Method.descriptors` returns the vectors in the space where
that distance is measured, so mesh-as-query retrieval uses the same geometry.

- :class:`ShapeDNA` (Reuter, Wolter, Peinecke, "Laplace-Beltrami spectra as 'Shape-DNA' of
  surfaces and solids", Computer-Aided Design 38(4), 2006): the first ``n_eigs``
  eigenvalues of the unit-area mesh.
- :class:`HKSDescriptor` (Sun, Ovsjanikov, Guibas, "A concise and provably informative
  multi-scale signature based on heat diffusion", SGP 2009): per-vertex heat kernel
  signature, pooled over the vertices.
- :class:`WKSDescriptor` (Aubry, Schlickewei, Cremers, "The wave kernel signature: a quantum
  mechanical approach to shape analysis", ICCV Workshops 2011): per-vertex wave kernel
  signature, pooled the same way.

The per-vertex signatures are pooled with the vertex masses as weights (the lumped areas,
which sum to 1 on a unit-area mesh), so the descriptors do not depend on vertex order and
converge as a mesh is refined; the mesh is already scaled to unit area by the spectrum,
so they are scale-invariant. HKS and WKS features are standardised (z-scores) with means
and standard deviations learnt in ``fit`` from the training meshes only; their time and
energy grids are learnt there too (see :class:`HKSDescriptor`), so their
:meth:`descriptors` need a fitted method, while ShapeDNA's do not.

Choices (docs/method.md §5.7). The variants below were compared with cotangent spectra,
``p = 20``, on the cached FAUST (``faust_5k``) and TOSCA (``tosca_5k``) collections, by
the 10-fold model-as-query protocol (mAP, accuracy) and by mesh-as-query mAP over the
whole collection (:func:`rmvm.evaluation.retrieval.retrieval_measures`, descriptors
fitted on the whole collection). That comparison is not in a benchmark record; the
defaults' figures on every collection are in ``benchmarks/results/collections.md``,
"Every method on every collection".

- ShapeDNA uses log eigenvalues: they beat Reuter's ``lambda_i / i`` and the raw
  eigenvalues on FAUST (the harder set: one body shape per class) and tie with
  ``lambda_i / i`` on TOSCA's model-as-query protocol.
- HKS and WKS pool a mass-weighted histogram of the log signature: it beats its mean and
  standard deviation (``"moments"``) for both signatures on FAUST and for HKS on TOSCA;
  the distribution of the signature over the surface says more than its first two
  moments.
- HKS uses 16 heat times: with 20 eigenpairs more add nothing (HKS is smooth in
  ``log t``).
- WKS keeps the paper's 100 energies, which its ``sigma = 7 delta`` rule needs: with fewer
  energies the band gets wide and the margins eat the range.

:data:`rmvm.evaluation.registry.METHODS` names them ``shapedna``, ``hks`` and ``wks``; its
factories take the RMVM classifier's keyword parameters and use only ``n_eigs``.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence

import numpy as np
from scipy.spatial.distance import cdist
from sklearn.exceptions import NotFittedError
from threadpoolctl import threadpool_limits

from rmvm.evaluation.methods import Method
from rmvm.signatures import (
    heat_kernel_signature,
    hks_times,
    wave_kernel_signature,
    wks_energies,
)
from rmvm.spectrum import Spectrum, first_eigenpairs

__all__ = [
    "HKSDescriptor",
    "ShapeDNA",
    "WKSDescriptor",
    "heat_kernel_signature",
    "hks_times",
    "pool_signature",
    "wave_kernel_signature",
    "wks_energies",
]

#: Pooling rules of the per-vertex signatures.
POOLINGS = ("moments", "histogram")
#: ShapeDNA eigenvalue transforms before the Euclidean distance.
SHAPEDNA_TRANSFORMS = ("log", "index", "raw")
#: Smallest signature value whose log is taken (WKS can vanish on nodal lines).
_LOG_FLOOR = 1e-12

# The per-mesh products are small ((n_vertices, p) by (p, n_times)): multithreaded BLAS
# only adds synchronisation there and is slower on a loaded machine, as in matching
# (benchmarks/speed-2026-12-13.md, "Summary", BLAS threads in matching), so the signatures are
# computed with one BLAS thread (as RMVMClassifier does).


# --------------------------------------------------------------------------- pooling


def pool_signature(
    values: np.ndarray,
    mass: np.ndarray,
    pooling: str = "moments",
    edges: tuple[np.ndarray, np.ndarray] | None = None,
    n_bins: int = 8,
) -> np.ndarray:
    """Pool per-vertex features into one vector, weighting vertices by their mass.

    Parameters
    ----------
    values : numpy.ndarray, shape (n_vertices, n_features)
        Per-vertex features (the log of a signature).
    mass : numpy.ndarray, shape (n_vertices,)
        Non-negative vertex weights.
    pooling : {"moments", "histogram"}
        ``"moments"``: the weighted mean of each column, then its weighted standard
        deviation, shape ``(2 * n_features,)``. ``"histogram"``: for each column, the
        share of the mass in ``n_bins`` equal bins between ``edges[0][c]`` and
        ``edges[1][c]`` (values outside go to the end bins), shape
        ``(n_features * n_bins,)``, column-major (all bins of column 0 first).
    edges : (lo, hi) of arrays of shape (n_features,), optional
        Required for ``"histogram"``.
    n_bins : int

    Returns
    -------
    numpy.ndarray, shape (2 * n_features,) or (n_features * n_bins,)
    """
    w = np.asarray(mass, dtype=np.float64)
    w = w / w.sum()
    if pooling == "moments":
        mean = w @ values
        centred = values - mean
        centred *= centred
        var = w @ centred
        return np.concatenate([mean, np.sqrt(np.maximum(var, 0.0))])
    if pooling == "histogram":
        if edges is None:
            raise ValueError("histogram pooling needs bin edges")
        lo, hi = edges
        width = np.where(hi > lo, hi - lo, 1.0)
        idx = np.clip(((values - lo) / width * n_bins).astype(np.int64), 0, n_bins - 1)
        n_features = values.shape[1]
        flat = idx + n_bins * np.arange(n_features)
        hist = np.bincount(flat.ravel(), weights=np.repeat(w, n_features),
                           minlength=n_features * n_bins)
        return hist
    raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")


# --------------------------------------------------------------------------- classifiers


def _as_spectra(spectra: Sequence[Spectrum], n_eigs: int) -> list[Spectrum]:
    """Check the items and truncate them to ``n_eigs`` eigenpairs."""
    out = []
    for i, item in enumerate(spectra):
        if not isinstance(item, Spectrum):
            raise TypeError(f"item {i} is a {type(item).__name__}, expected a Spectrum")
        out.append(first_eigenpairs(item, n_eigs, f"item {i}"))
    return out


class _NearestMean(Method):
    """Nearest class mean over :meth:`descriptors` (Euclidean)."""

    #: Eigenpairs used (set by each subclass's constructor).
    n_eigs: int

    def fit(self, spectra: Sequence[Spectrum], labels: Sequence[str]) -> _NearestMean:
        """Learn the descriptor settings, then each class's mean descriptor.

        Parameters
        ----------
        spectra : sequence of Spectrum, length n
            At least ``n_eigs`` eigenpairs each.
        labels : sequence of str, length n

        Returns
        -------
        self
        """
        y = np.asarray([str(v) for v in labels])
        if len(y) != len(spectra):
            raise ValueError(f"{len(spectra)} spectra but {len(y)} labels")
        if len(y) == 0:
            raise ValueError("cannot fit on an empty collection")
        checked = _as_spectra(spectra, self.n_eigs)
        with threadpool_limits(limits=1, user_api="blas"):
            x = self._fit_descriptors(checked)
        self.classes_ = np.unique(y)
        self.class_means_ = np.stack([x[y == c].mean(axis=0) for c in self.classes_])
        return self

    def decision_function(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        """Minus the distance to each class mean.

        Returns
        -------
        numpy.ndarray, shape (n_meshes, n_classes)
            Columns in the order of ``classes_``.
        """
        if not hasattr(self, "class_means_"):
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet")
        return -self.descriptor_distance(self.descriptors(spectra), self.class_means_)

    def descriptor_distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Euclidean distances between descriptor rows, shape (len(a), len(b))."""
        return cdist(np.atleast_2d(a), np.atleast_2d(b))

    @abstractmethod
    def descriptors(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        """Descriptors, shape (n_meshes, n_features), in the space of the distance."""

    def _fit_descriptors(self, spectra: list[Spectrum]) -> np.ndarray:
        """Learn what :meth:`descriptors` needs from the training spectra (no labels);
        returns their descriptors, shape (n, n_features)."""
        return self.descriptors(spectra)


class ShapeDNA(_NearestMean):
    """ShapeDNA: the eigenvalue sequence of the unit-area mesh (Reuter et al. 2006).

    The descriptor is the first ``n_eigs`` non-trivial eigenvalues
    ``lambda_1 <= ... <= lambda_p`` of the mesh scaled to unit area (the spectrum already
    is), transformed so that a Euclidean distance weighs the indices evenly:

    - ``"log"`` (default): ``log lambda_i``. Weyl's law, ``lambda_i ~ 4 pi i / area``,
      makes the raw eigenvalues grow linearly, so raw differences are dominated by the
      highest indices, and the relative spread of a pose family is about the same at every
      index; logs turn relative differences into absolute ones, weighing each index by
      its *relative* variation.
    - ``"index"``: ``lambda_i / i``, Reuter's normalisation (the Weyl growth divided out,
      each coordinate ~ ``4 pi / area``).
    - ``"raw"``: the eigenvalues themselves (the 2006 paper's plain Euclidean distance).

    ``"log"`` is the default: it beats ``"index"`` and ``"raw"`` on FAUST and ties with
    ``"index"`` on TOSCA's model-as-query protocol (module docstring, "Choices").

    Parameters
    ----------
    n_eigs : int
        Number of eigenvalues used (spectra must have at least that many).
    transform : {"log", "index", "raw"}

    Attributes
    ----------
    classes_ : numpy.ndarray of str, shape (n_classes,)
    class_means_ : numpy.ndarray, shape (n_classes, n_eigs)
        Mean transformed descriptor of each class.
    """

    name = "shapedna"

    def __init__(self, n_eigs: int = 20, transform: str = "log") -> None:
        self.n_eigs = int(n_eigs)
        self.transform = transform
        if self.n_eigs < 1:
            raise ValueError(f"n_eigs must be at least 1, got {n_eigs}")
        if transform not in SHAPEDNA_TRANSFORMS:
            raise ValueError(f"transform must be one of {SHAPEDNA_TRANSFORMS}, "
                             f"got {transform!r}")

    def get_params(self) -> dict:
        return {"n_eigs": self.n_eigs, "transform": self.transform}

    def descriptors(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        """Transformed eigenvalues, shape (n_meshes, n_eigs). No fit needed."""
        spectra = _as_spectra(spectra, self.n_eigs)
        lam = np.array([s.eigenvalues for s in spectra], dtype=np.float64)
        lam = lam.reshape(len(spectra), self.n_eigs)
        if self.transform == "log":
            return np.log(lam)
        if self.transform == "index":
            return lam / np.arange(1, self.n_eigs + 1)
        return lam


class _PooledSignature(_NearestMean):
    """Shared machinery of the HKS and WKS descriptors (grid, pooling, standardisation)."""

    #: Pooling rule and histogram bins (set by each subclass's constructor).
    pooling: str
    n_bins: int

    def _make_grid(self, lambda_min: float, lambda_max: float) -> None:
        raise NotImplementedError

    def _signature(self, spectrum: Spectrum) -> np.ndarray:
        raise NotImplementedError

    def _log_signature(self, spectrum: Spectrum) -> np.ndarray:
        sig = self._signature(spectrum)
        np.maximum(sig, _LOG_FLOOR, out=sig)
        return np.log(sig, out=sig)

    def _fit_descriptors(self, spectra: list[Spectrum]) -> np.ndarray:
        # One grid for every mesh, from the training spectra's geometric-mean first and
        # last eigenvalues: per-mesh grids would evaluate meshes at different scales.
        lam = np.array([s.eigenvalues for s in spectra])
        self.lambda_range_ = (float(np.exp(np.mean(np.log(lam[:, 0])))),
                              float(np.exp(np.mean(np.log(lam[:, -1])))))
        self._make_grid(*self.lambda_range_)
        if self.pooling == "histogram":
            # Two passes (range, then histograms) rather than holding every mesh's
            # (n_vertices, grid) signature: 90 meshes of 5k vertices would take 360 MB.
            lo = hi = None
            for s in spectra:
                v = self._log_signature(s)
                lo = v.min(axis=0) if lo is None else np.minimum(lo, v.min(axis=0))
                hi = v.max(axis=0) if hi is None else np.maximum(hi, v.max(axis=0))
            self.bin_edges_ = (lo, hi)
        raw = self._pooled(spectra)
        self.feature_mean_ = raw.mean(axis=0)
        std = raw.std(axis=0)
        # A feature constant over the training set carries nothing: do not amplify noise.
        self.feature_scale_ = np.where(std > 1e-12 * (1.0 + np.abs(self.feature_mean_)),
                                       std, 1.0)
        return (raw - self.feature_mean_) / self.feature_scale_

    def _pooled(self, spectra: list[Spectrum]) -> np.ndarray:
        edges = getattr(self, "bin_edges_", None)
        return np.stack([pool_signature(self._log_signature(s), s.mass, self.pooling, edges,
                                        self.n_bins) for s in spectra])

    def descriptors(self, spectra: Sequence[Spectrum]) -> np.ndarray:
        """Pooled log-signatures, standardised with the training statistics.

        Returns
        -------
        numpy.ndarray, shape (n_meshes, 2 * grid) for ``"moments"``, (n_meshes, grid *
        n_bins) for ``"histogram"``

        Raises
        ------
        sklearn.exceptions.NotFittedError
            Before :meth:`fit` (the grid and the standardisation are learnt there).
        """
        if not hasattr(self, "feature_scale_"):
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet: its grid "
                                 "and standardisation are learnt from the training set")
        spectra = _as_spectra(spectra, self.n_eigs)
        if not spectra:
            return np.zeros((0, self.feature_mean_.size))
        with threadpool_limits(limits=1, user_api="blas"):
            return (self._pooled(spectra) - self.feature_mean_) / self.feature_scale_


class HKSDescriptor(_PooledSignature):
    """Global Heat Kernel Signature descriptor (Sun, Ovsjanikov, Guibas 2009).

    Per vertex, ``h_t(x) = sum_{i>=0} exp(-lambda_i t) phi_i(x)^2`` including the constant
    mode (see :func:`heat_kernel_signature`), at ``n_times`` times log-spaced over
    ``[4 ln 10 / lambda_p, 4 ln 10 / lambda_1]`` as in the paper (:func:`hks_times`). The
    grid is the same for every mesh: ``lambda_1`` and ``lambda_p`` are the geometric means
    over the training spectra (meshes are unit-area, so no further scale normalisation
    is needed, and the heat-trace normalisation ``h_t / sum_i exp(-lambda_i t)`` is not
    applied since it would discard the eigenvalue information). ``log h_t`` is pooled over
    the vertices with the masses as weights (:func:`pool_signature`): by default as a
    histogram per time, ``n_bins`` equal bins spanning the training meshes' range of
    ``log h_t`` at that time (values of new meshes beyond it fall in the end bins), each
    entry the share of the surface area in the bin; ``"moments"`` gives the weighted mean
    and standard deviation per time instead. Each feature is then standardised with
    training statistics and classes are compared by Euclidean distance to their mean.
    The defaults (16 times, 8 bins, histogram) beat moments on FAUST and TOSCA in both
    protocols (module docstring, "Choices").

    Parameters
    ----------
    n_eigs : int
        Eigenpairs used (the first ``n_eigs`` of each spectrum).
    n_times : int
        Number of diffusion times.
    pooling : {"moments", "histogram"}
    n_bins : int
        Bins per time for ``"histogram"`` (equal bins over the training range).

    Attributes
    ----------
    classes_ : numpy.ndarray of str
    times_ : numpy.ndarray, shape (n_times,)
    lambda_range_ : (float, float)
        Geometric-mean ``lambda_1`` and ``lambda_p`` of the training spectra.
    feature_mean_, feature_scale_ : numpy.ndarray, shape (n_features,)
        Standardisation.
    class_means_ : numpy.ndarray, shape (n_classes, n_features)
    """

    name = "hks"

    def __init__(self, n_eigs: int = 20, n_times: int = 16, pooling: str = "histogram",
                 n_bins: int = 8) -> None:
        self.n_eigs = int(n_eigs)
        self.n_times = int(n_times)
        self.pooling = pooling
        self.n_bins = int(n_bins)
        if self.n_eigs < 1 or self.n_times < 1 or self.n_bins < 1:
            raise ValueError("n_eigs, n_times and n_bins must be at least 1")
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")

    def get_params(self) -> dict:
        return {"n_eigs": self.n_eigs, "n_times": self.n_times, "pooling": self.pooling,
                "n_bins": self.n_bins}

    def _make_grid(self, lambda_min: float, lambda_max: float) -> None:
        self.times_ = hks_times(lambda_min, lambda_max, self.n_times)

    def _signature(self, spectrum: Spectrum) -> np.ndarray:
        return heat_kernel_signature(spectrum, self.times_)


class WKSDescriptor(_PooledSignature):
    """Global Wave Kernel Signature descriptor (Aubry, Schlickewei, Cremers 2011).

    Per vertex, ``wks(x, e)`` of :func:`wave_kernel_signature` over the non-trivial
    eigenpairs, at ``n_energies`` log-energies linearly spaced in
    ``[log lambda_1 + 2 sigma, log lambda_p - 2 sigma]`` with ``sigma = 7 delta``,
    ``delta = (log lambda_p - log lambda_1) / n_energies`` (the paper's choices,
    :func:`wks_energies`); ``lambda_1``, ``lambda_p`` are geometric means over the training
    spectra, so every mesh is evaluated at the same energies. ``log wks`` (floored at
    ``1e-12``) is pooled with the masses as weights like :class:`HKSDescriptor`'s, by
    default into an 8-bin histogram per energy (the mass-weighted mean of ``wks`` itself
    is 1 at every energy, so the raw values' mean would carry nothing), standardised with
    training statistics, and classified by the nearest class mean. The default histogram
    beats moments on FAUST (module docstring, "Choices").

    Parameters
    ----------
    n_eigs : int
    n_energies : int
        More than ``4 * sigma_scale``.
    sigma_scale : float
        ``sigma / delta`` (7 in the paper).
    pooling : {"moments", "histogram"}
    n_bins : int

    Attributes
    ----------
    classes_ : numpy.ndarray of str
    energies_ : numpy.ndarray, shape (n_energies,)
    sigma_ : float
    lambda_range_ : (float, float)
    feature_mean_, feature_scale_ : numpy.ndarray, shape (n_features,)
    class_means_ : numpy.ndarray, shape (n_classes, n_features)
    """

    name = "wks"

    def __init__(self, n_eigs: int = 20, n_energies: int = 100, sigma_scale: float = 7.0,
                 pooling: str = "histogram", n_bins: int = 8) -> None:
        self.n_eigs = int(n_eigs)
        self.n_energies = int(n_energies)
        self.sigma_scale = float(sigma_scale)
        self.pooling = pooling
        self.n_bins = int(n_bins)
        if self.n_eigs < 2:
            raise ValueError(f"WKS needs at least 2 eigenpairs, got n_eigs={n_eigs}")
        if self.n_energies <= 4 * self.sigma_scale:
            raise ValueError(f"n_energies must exceed 4 * sigma_scale, got {n_energies}")
        if self.n_bins < 1:
            raise ValueError("n_bins must be at least 1")
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")

    def get_params(self) -> dict:
        return {"n_eigs": self.n_eigs, "n_energies": self.n_energies,
                "sigma_scale": self.sigma_scale, "pooling": self.pooling,
                "n_bins": self.n_bins}

    def _make_grid(self, lambda_min: float, lambda_max: float) -> None:
        self.energies_, self.sigma_ = wks_energies(lambda_min, lambda_max, self.n_energies,
                                                   self.sigma_scale)

    def _signature(self, spectrum: Spectrum) -> np.ndarray:
        return wave_kernel_signature(spectrum, self.energies_, self.sigma_)

