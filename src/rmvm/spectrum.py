"""Laplace-Beltrami spectra of meshes: eigensolve, normalisation, sign rule, sampling order.

Conventions
-----------
- The mesh is centred (area-weighted centroid at the origin) and scaled to unit total area
  before the operator is built (``normalize=True``), so eigenvalues are scale-invariant.
- ``S phi = lambda A phi`` (see :mod:`rmvm.laplacian`): eigenvalues ascending, the constant
  ``lambda_0 = 0`` dropped, the next ``p`` kept.
- **Inner product.** ``Spectrum.eigenvectors`` are *mass-orthonormal*:
  ``Phi_A^T diag(mass) Phi_A = I_p``. Their entries are function values at the vertices
  (they do not shrink as the mesh is refined). The point of the Stiefel manifold that the
  paper works with is ``Phi = diag(sqrt(mass)) Phi_A``, which has orthonormal columns
  (``Spectrum.stiefel()``); every distance of the model is computed on it.
- **Sign rule.** Each eigenvector is flipped so that its mass-weighted third moment
  ``sum_j a_j phi_j^3`` is positive; when that moment is negligible
  (below ``1e-6`` of ``sum_j a_j |phi_j|^3``) the value of largest magnitude is made
  positive. Both rules ignore vertex order, so permuted copies of a mesh get the same signs.
- **Sampling order.** ``Spectrum.order`` is a farthest-point ordering of the vertices
  (Euclidean, on the normalised mesh, or the mesh as given with ``normalize=False``,
  starting at the vertex farthest from the plain mean of the vertex positions, not from the
  area-weighted centroid; :func:`farthest_point_order`):
  every prefix is a well-spread sample, used by the sampled matching strategy.
- **Solver fallbacks.** Shift-invert Lanczos at a small negative shift, then at a larger
  one, then a dense solve (at most :data:`DENSE_LIMIT` vertices), then LOBPCG;
  ``Spectrum.info["solver"]`` names the one used. An attempt that raises (a singular
  factorisation, ARPACK non-convergence, ...) or whose result is unusable leads to the
  next. Unusable: not ``p + 1`` eigenpairs of ``n_vertices`` entries, NaN or inf, a
  negative eigenvalue, a relative residual of ``1e-6`` or more, a smallest eigenvalue that
  is not ~0 (the constant null vector missed), zero or not mass-orthogonal eigenvectors
  (an eigenpair repeated). When no attempt is left, :class:`rmvm.SpectrumError` names the
  mesh and each attempt's reason; a second ~0 eigenvalue (a disconnected mesh) is refused
  the same way.
- **Files.** :meth:`Spectrum.to_npz` writes a spectrum as a plain ``.npz`` (the layout of
  the spectra cache entries); :meth:`Spectrum.from_npz` reads it back.
- **Repeated eigenvalues** (symmetric shapes: multiplicity 3, 5, ... on a sphere). Inside
  a degenerate block the basis is whatever the solver returned (it spans the eigenspace;
  any orthonormal basis of it is as valid), and the sign rule fixes only the signs of
  those columns, not their rotation: different solvers or vertex orders may give different
  bases. The model does not depend on it, since its distance optimises over a rotation of
  the eigenvectors; cutting ``p`` inside a block keeps a solver-chosen part of the space.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import operator
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, SupportsIndex, cast

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from rmvm import geometry
from rmvm._errors import SpectrumError
from rmvm._json import jsonable
from rmvm._npzio import read_npz, write_npz_atomic
from rmvm._version import __version__
from rmvm.laplacian import OPERATORS, compute_laplacian
from rmvm.mesh import Mesh, limit_vertices
from rmvm.mesh_io import MeshLike, as_mesh

logger = logging.getLogger(__name__)

#: Meshes up to this size are solved densely when the sparse solver fails or is pointless.
DENSE_LIMIT = 3000
#: Fill-reducing ordering of the symmetric-mode SuperLU factorisation of ``S - sigma A``
#: (:func:`_shift_invert`). Measured in benchmarks/SPEED.md against eigsh's default
#: (COLAMD, partial pivoting).
SHIFT_INVERT_ORDERING = "MMD_AT_PLUS_A"
#: Most Arnoldi restarts of one shift-invert solve (ARPACK's default is ``10 n``). Every
#: mesh of ../shared/data converges within 10; a solve that has not converged by then is
#: stuck on a degenerate operator (zero-area triangles gave hours at 50k vertices), and
#: the next attempt of :func:`_solve` is tried instead.
SHIFT_INVERT_MAXITER = 300
#: Shift-invert is tried first above this many vertices, dense ``eigh`` first below: about
#: the size where shift-invert overtakes the dense solve (benchmarks/speed-2026-12-13.md, "Summary",
#: eigensolver, and "Eigensolver comparison"). LOBPCG is never faster there, so it stays
#: the last fallback; CHOLMOD (via cholespy; scikit-sparse does not build here) is not
#: used, being slower than the symmetric SuperLU on belkin.
SHIFT_INVERT_MIN_VERTICES = 200
#: Smallest ``SpectrumSettings.max_vertices``: fewer is not a working resolution.
MIN_MAX_VERTICES = 100

#: The arrays of a spectrum file (:meth:`Spectrum.to_npz`), besides the ``__meta__`` record.
NPZ_ARRAYS = ("eigenvalues", "eigenvectors", "mass", "order")
#: What rmvm 0.1.0 before the rename called the farthest-point order in a file.
_LEGACY_NPZ_NAMES = {"order": "sample"}


@dataclass(frozen=True, eq=False)
class Spectrum:
    """The ``p`` smallest non-trivial eigenpairs of one mesh, with what matching needs.

    Attributes
    ----------
    eigenvalues : numpy.ndarray, shape (p,), float64
        Ascending, positive (unit-area mesh when normalised).
    eigenvectors : numpy.ndarray, shape (n_vertices, p), float64
        Mass-orthonormal: ``eigenvectors.T @ (mass[:, None] * eigenvectors) = I``.
    mass : numpy.ndarray, shape (n_vertices,), float64
        Lumped vertex areas of the (normalised) mesh; they sum to 1 when normalised.
    order : numpy.ndarray, shape (n_order,), int64
        Farthest-point order of the vertices (a prefix of it is a spread-out sample).
    settings : dict
        How it was computed: ``laplacian``, ``laplacian_params``, ``n_eigs``, ``normalize``
        (:meth:`SpectrumSettings.as_dict`). Two spectra are comparable only if their
        settings are equal.
    faces_digest : str
        Digest of the triangulation; equal digests mean vertex correspondence.
    source : str or None
        File the mesh came from.
    info : dict
        Solver diagnostics (``solver``, ``residual``, ``lambda0``) and facts about the mesh
        (``filled_holes``; ``topology`` and ``roughness``: :func:`rmvm.geometry.topology`,
        :func:`rmvm.geometry.roughness`), not part of the identity.
    """

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    mass: np.ndarray
    order: np.ndarray
    settings: dict
    faces_digest: str = ""
    source: str | None = None
    info: dict = field(default_factory=dict)

    @property
    def n_eigs(self) -> int:
        """Number of eigenpairs ``p``."""
        return int(self.eigenvalues.shape[0])

    @property
    def n_vertices(self) -> int:
        """Number of mesh vertices."""
        return int(self.eigenvectors.shape[0])

    def stiefel(self) -> np.ndarray:
        """``diag(sqrt(mass)) @ eigenvectors``: orthonormal columns, shape (n_vertices, p)."""
        return np.sqrt(self.mass)[:, None] * self.eigenvectors

    def truncated(self, p: int) -> Spectrum:
        """The first ``p`` eigenpairs only (same mesh, same signs)."""
        if not 1 <= p <= self.n_eigs:
            raise ValueError(f"cannot truncate a spectrum of {self.n_eigs} eigenpairs to {p}")
        settings = dict(self.settings, n_eigs=p)
        return Spectrum(
            self.eigenvalues[:p], self.eigenvectors[:, :p], self.mass, self.order,
            settings, self.faces_digest, self.source, dict(self.info),
        )

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write the spectrum to a plain ``.npz`` file (atomically; no pickle).

        Parameters
        ----------
        path : str or os.PathLike
            Destination (parent folders are created); the name is kept as given.

        Returns
        -------
        pathlib.Path
            The file written.

        Notes
        -----
        The file is an ordinary NumPy ``.npz`` archive, readable without rmvm by
        ``numpy.load(path)`` (no ``allow_pickle`` needed). It holds five arrays:

        ``eigenvalues`` : float64, shape (p,)
            ``lambda_1 <= ... <= lambda_p``, all positive: the constant eigenpair
            ``lambda_0 = 0`` is not stored. They solve ``S phi = lambda A phi`` with ``S``
            positive semi-definite, so ``A^-1 S`` approximates ``-Delta`` (positive
            sign convention: ``l (l + 1)`` on the unit sphere), on the mesh scaled to unit
            area when ``settings["normalize"]`` is true.
        ``eigenvectors`` : float64, shape (n_vertices, p)
            Column ``k`` belongs to ``eigenvalues[k]``; row ``j`` is vertex ``j`` of the
            mesh after the repairs of :func:`rmvm.mesh.mesh_from_arrays` (file order of
            the vertices kept). Mass-orthonormal:
            ``eigenvectors.T @ (mass[:, None] * eigenvectors) = I``; signs fixed by the
            sign rule of the module docstring.
        ``mass`` : float64, shape (n_vertices,)
            The lumped vertex areas ``a_j`` (the diagonal of ``A``); they sum to 1 when
            normalised.
        ``order`` : int64, shape (n_order,)
            Farthest-point order of the vertices (module docstring).
        ``__meta__`` : uint8, shape (n_bytes,)
            A UTF-8 JSON object, ``json.loads(f["__meta__"].tobytes())``: ``settings``
            (:meth:`SpectrumSettings.as_dict`), ``faces_digest``, ``source``, ``info``
            (solver diagnostics) and ``version`` (of rmvm that wrote it).
        """
        return write_npz_atomic(path, spectrum_arrays(self), spectrum_meta(self))

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str]) -> Spectrum:
        """Read a spectrum written by :meth:`to_npz` (or a spectra cache entry).

        Parameters
        ----------
        path : str or os.PathLike
            The ``.npz`` file.

        Returns
        -------
        Spectrum
            Equal, array for array, to the one written.

        Raises
        ------
        FileNotFoundError
            When the file does not exist.
        ValueError
            When it is not a spectrum file (not an ``.npz`` archive, damaged, arrays
            missing or of inconsistent shapes, no metadata); the message names the file.
        """
        try:
            arrays, meta = read_npz(path)
            return spectrum_from_record(arrays, meta)
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not an rmvm spectrum file ({exc})") from None


def spectrum_arrays(spectrum: Spectrum) -> dict[str, np.ndarray]:
    """The arrays of a spectrum file (:meth:`Spectrum.to_npz`), by name."""
    return {name: getattr(spectrum, name) for name in NPZ_ARRAYS}


def spectrum_meta(spectrum: Spectrum) -> dict:
    """The JSON record of a spectrum file (:meth:`Spectrum.to_npz`)."""
    return {"settings": spectrum.settings, "faces_digest": spectrum.faces_digest,
            "source": spectrum.source, "info": jsonable(spectrum.info),
            "version": __version__}


def spectrum_from_record(arrays: Mapping[str, np.ndarray], meta: Mapping) -> Spectrum:
    """The spectrum of the arrays and JSON record of a spectrum file.

    Raises
    ------
    KeyError
        An array or the ``settings`` record is missing.
    ValueError
        The arrays' shapes do not fit together.
    """
    arrays = {**{new: arrays[old] for new, old in _LEGACY_NPZ_NAMES.items() if old in arrays},
              **arrays}
    missing = [name for name in NPZ_ARRAYS if name not in arrays]
    if missing:
        raise KeyError(f"missing arrays {missing}")
    lam, phi = arrays["eigenvalues"], arrays["eigenvectors"]
    if phi.ndim != 2 or lam.shape != (phi.shape[1],) or arrays["mass"].shape != (phi.shape[0],):
        raise ValueError("inconsistent array shapes")
    return Spectrum(
        eigenvalues=lam.astype(np.float64), eigenvectors=phi.astype(np.float64),
        mass=arrays["mass"].astype(np.float64), order=arrays["order"].astype(np.int64),
        settings=meta["settings"], faces_digest=meta.get("faces_digest", ""),
        source=meta.get("source"), info=meta.get("info", {}),
    )


def first_eigenpairs(spectrum: Spectrum, n_eigs: int, where: str) -> Spectrum:
    """The spectrum cut to its first ``n_eigs`` eigenpairs (itself when it has exactly those).

    Raises
    ------
    ValueError
        Naming ``where`` and the spectrum's source, when it has fewer than ``n_eigs``.
    """
    if spectrum.n_eigs < n_eigs:
        raise ValueError(f"{where} ({spectrum.source or 'spectrum'}) has {spectrum.n_eigs} "
                         f"eigenpairs, needs n_eigs={n_eigs}")
    return spectrum if spectrum.n_eigs == n_eigs else spectrum.truncated(n_eigs)


@dataclass(frozen=True, init=False)
class SpectrumSettings:
    """How spectra are computed: the one place where the spectrum defaults live.

    Immutable and hashable; two spectra are comparable only if they were computed with
    equal settings (``sample_size`` aside: it is the length of the stored sample order,
    not a property of the eigenpairs).

    Parameters
    ----------
    laplacian : {"cotangent", "belkin", "belkin-geodesic"}
        Operator (:data:`rmvm.laplacian.OPERATORS`); default ``"cotangent"``
        (docs/method.md §1.3; the operators are compared in benchmarks/results/core.md).
    n_eigs : int
        ``p``, the number of non-trivial eigenpairs kept (at least 1; default 20).
    laplacian_params : mapping or iterable of (name, value) pairs
        Operator parameters (``t``, ``rho``, ``distance`` for the Belkin operators), in the
        units of the normalised mesh when ``normalize`` is true. Stored as a tuple of
        ``(name, value)`` pairs sorted by name, values as given; default none (the
        operator's own defaults).
    normalize : bool
        Centre the mesh and scale it to unit area first (default).
    sample_size : int
        Length of the farthest-point order stored in ``Spectrum.order`` (at least 1;
        default 1000, enough for any sampled matching).
    max_vertices : int or None
        Working resolution: a mesh with more vertices is decimated to at most this many
        (quadric edge collapse, :func:`rmvm.mesh.limit_vertices`) before the operator is
        built, so that a 1M-vertex scan costs what a ``max_vertices`` one does; the
        spectrum (its eigenvectors, ``n_vertices``, ``faces_digest``) is then that of the
        decimated mesh. At least 100; default ``None``: every mesh at full resolution
        (benchmarks/bigmesh.md measures the effect on mAP). Recorded by :meth:`as_dict`
        (and so in cache keys and models) only when set.
    fill_holes : bool
        Close every boundary loop (holes, cuts, open ends) with a fan of triangles around
        its centroid (:func:`rmvm.geometry.fill_holes`) before the operator is built
        (default); see :func:`compute_spectrum` for what the spectrum then holds. A scan's
        holes otherwise move the eigenvalues by several times the spread of a class
        (docs/method.md §2.8). Recorded by :meth:`as_dict` only when true, so that a
        dictionary without it (an earlier version's) means ``False``.

    Raises
    ------
    ValueError
        For an unknown operator, ``n_eigs < 1``, ``sample_size < 1``,
        ``max_vertices < 100`` or a non-integer count.
    """

    laplacian: str = "cotangent"
    n_eigs: int = 20
    laplacian_params: tuple[tuple[str, object], ...] = ()
    normalize: bool = True
    sample_size: int = 1000
    max_vertices: int | None = None
    fill_holes: bool = True

    # The defaults are the fields' above (class-scope names, read when ``def`` runs).
    def __init__(self, laplacian: str = laplacian, n_eigs: int = n_eigs,
                 laplacian_params: Mapping[str, object] | Iterable[tuple[str, object]]
                 = laplacian_params,
                 normalize: bool = normalize, sample_size: int = sample_size,
                 max_vertices: int | None = max_vertices,
                 fill_holes: bool = fill_holes) -> None:
        # Hand-written (the generated one would type laplacian_params as the stored pairs
        # only): a mapping is accepted too, and __post_init__ normalises every field.
        object.__setattr__(self, "laplacian", laplacian)
        object.__setattr__(self, "n_eigs", n_eigs)
        object.__setattr__(self, "laplacian_params", laplacian_params)
        object.__setattr__(self, "normalize", normalize)
        object.__setattr__(self, "sample_size", sample_size)
        object.__setattr__(self, "max_vertices", max_vertices)
        object.__setattr__(self, "fill_holes", fill_holes)
        self.__post_init__()

    def __post_init__(self) -> None:
        if self.laplacian not in OPERATORS:
            valid = ", ".join(repr(k) for k in OPERATORS)
            raise ValueError(f"unknown Laplacian operator {self.laplacian!r}; valid names: "
                             f"{valid}")
        params = self.laplacian_params
        items = params.items() if isinstance(params, Mapping) else (params or ())
        try:
            pairs = tuple(sorted(dict(items).items()))
        except (TypeError, ValueError):
            raise ValueError(f"laplacian_params must be a mapping of parameter names to "
                             f"values, got {params!r}") from None
        if not all(isinstance(k, str) for k, _ in pairs):
            raise ValueError(f"laplacian_params names must be strings, got {params!r}")
        object.__setattr__(self, "laplacian", str(self.laplacian))
        object.__setattr__(self, "laplacian_params", pairs)
        object.__setattr__(self, "n_eigs", _count("n_eigs", self.n_eigs))
        object.__setattr__(self, "normalize", bool(self.normalize))
        object.__setattr__(self, "fill_holes", bool(self.fill_holes))
        object.__setattr__(self, "sample_size", _count("sample_size", self.sample_size))
        if self.max_vertices is not None:
            limit = _count("max_vertices", self.max_vertices)
            if limit < MIN_MAX_VERTICES:
                raise ValueError(f"max_vertices must be at least {MIN_MAX_VERTICES} (or "
                                 f"None: no limit), got {limit}")
            object.__setattr__(self, "max_vertices", limit)

    def as_dict(self) -> dict:
        """The settings dictionary recorded in every :class:`Spectrum`, model and cache key.

        Returns
        -------
        dict
            ``{"laplacian": str, "laplacian_params": dict (sorted by name), "n_eigs": int,
            "normalize": bool}``, ``"max_vertices": int`` when it is set (left out when
            ``None``, so that the records and cache keys of full-resolution spectra are
            those of earlier versions) and ``"fill_holes": True`` when it is true (left out
            when false, likewise); ``sample_size`` is not part of it.
        """
        return {
            "laplacian": self.laplacian,
            "laplacian_params": dict(self.laplacian_params),
            "n_eigs": self.n_eigs,
            "normalize": self.normalize,
            **({} if self.max_vertices is None else {"max_vertices": self.max_vertices}),
            **({"fill_holes": True} if self.fill_holes else {}),
        }

    @classmethod
    def from_dict(cls, settings: Mapping, **overrides: object) -> SpectrumSettings:
        """The settings a recorded dictionary (:meth:`as_dict`, ``Spectrum.settings``,
        a model's ``spectrum_settings_``) describes, with ``overrides`` replacing fields
        (e.g. ``sample_size``, which the dictionary does not record).

        Raises
        ------
        KeyError
            When a recorded key (``laplacian``, ``laplacian_params``, ``n_eigs``,
            ``normalize``) is missing (``max_vertices`` may be: ``None``; ``fill_holes``
            may be: ``False``).
        ValueError
            As the constructor.
        """
        fields = {k: settings[k] for k in ("laplacian", "laplacian_params", "n_eigs",
                                           "normalize")}
        fields["max_vertices"] = settings.get("max_vertices")  # absent: no limit
        fields["fill_holes"] = bool(settings.get("fill_holes", False))  # absent: not filled
        return cls(**{**fields, **overrides})

    def replace(self, **changes: Any) -> SpectrumSettings:
        """A copy with ``changes`` (field names of this class) replaced, validated again."""
        return dataclasses.replace(self, **changes)


def _count(name: str, value: object) -> int:
    """``value`` as an int of at least 1, or a ``ValueError`` naming ``name``."""
    try:
        count = operator.index(cast(SupportsIndex, value))  # checked here, at run time
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if count < 1:
        raise ValueError(f"{name} must be at least 1, got {count}")
    return int(count)


def resolve_settings(settings: SpectrumSettings | None, overrides: Mapping[str, object]
                     ) -> SpectrumSettings:
    """``settings`` (default: ``SpectrumSettings()``) with ``overrides`` replaced.

    The one rule of :func:`compute_spectrum` and :func:`rmvm.batch.compute_spectra`:
    ``f(x, n_eigs=8)`` is ``f(x, SpectrumSettings(n_eigs=8))`` and
    ``f(x, s, n_eigs=8)`` is ``f(x, s.replace(n_eigs=8))``.

    Raises
    ------
    TypeError
        For an override that is not a field of :class:`SpectrumSettings`, or ``settings``
        of another type.
    ValueError
        As :class:`SpectrumSettings`.
    """
    if settings is None:
        settings = SpectrumSettings()
    elif not isinstance(settings, SpectrumSettings):
        raise TypeError(f"settings must be a SpectrumSettings, got {type(settings).__name__}")
    return settings.replace(**overrides) if overrides else settings


#: What :func:`compute_spectrum` records of the input mesh in ``Spectrum.info``:
#: :func:`rmvm.geometry.topology` and :func:`rmvm.geometry.roughness`.
MESH_INFO = ("topology", "roughness")


def mesh_info(mesh: Mesh) -> dict:
    """The :data:`MESH_INFO` entries of a mesh (as given: before any hole is filled)."""
    faces = np.asarray(mesh.faces)
    return {"topology": geometry.topology(mesh.n_vertices, faces),
            "roughness": geometry.roughness(np.asarray(mesh.vertices), faces)}


def with_mesh_info(spectrum: Spectrum, mesh: Mesh, settings: SpectrumSettings) -> Spectrum:
    """``spectrum`` with the :data:`MESH_INFO` entries of ``mesh`` in ``info``.

    Spectra cached before rmvm recorded them (:func:`compute_spectrum`) get them from the
    mesh they were computed from, as :func:`compute_spectrum` would (after
    ``settings.max_vertices``); a spectrum that has them is returned as it is.

    Parameters
    ----------
    spectrum : Spectrum
    mesh : Mesh
        The mesh ``spectrum`` was computed from.
    settings : SpectrumSettings
        Its settings.

    Returns
    -------
    Spectrum
    """
    if all(key in spectrum.info for key in MESH_INFO):
        return spectrum
    facts = mesh_info(limit_vertices(mesh, settings.max_vertices))
    return dataclasses.replace(spectrum, info={**spectrum.info, **facts})


def compute_spectrum(
    mesh: MeshLike, settings: SpectrumSettings | None = None, **overrides: object
) -> Spectrum:
    """Compute the spectrum of a mesh.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh, meshio.Mesh or (vertices, faces)
        A validated mesh (see :func:`rmvm.mesh_io.load_mesh`), or an object that
        :func:`rmvm.mesh_io.as_mesh` validates and repairs into one.
    settings : SpectrumSettings, optional
        Operator, ``p``, operator parameters, normalisation, sample length, working
        resolution (``max_vertices``: a larger mesh is decimated first); default
        ``SpectrumSettings()``.
    **overrides
        Fields of :class:`SpectrumSettings` replacing those of ``settings``
        (:func:`resolve_settings`): ``compute_spectrum(mesh, n_eigs=8)`` is
        ``compute_spectrum(mesh, SpectrumSettings(n_eigs=8))``.

    Returns
    -------
    Spectrum
        Its ``settings`` is ``settings.as_dict()``; with ``max_vertices``, its eigenvectors
        (and ``n_vertices``, ``faces_digest``) are those of the decimated mesh. With
        ``fill_holes`` and a mesh that has a boundary, the eigenvalues are those of the
        mesh with its boundary loops closed (normalised to unit area *with* the patches),
        and the eigenvectors, ``mass`` and ``order`` are restricted to the input's
        vertices (the patches' centre vertices are dropped): ``mass`` then sums to a little
        less than 1, and the eigenvectors are mass-orthonormalised again against it
        (symmetrically, so each moves as little as possible), so the conventions of
        :class:`Spectrum` hold for the input mesh. ``info["filled_holes"]`` counts the
        loops closed and ``info["filled_area"]`` is the patches' share of the area (both
        0 for a closed mesh). ``info["topology"]`` and ``info["roughness"]`` are
        :func:`rmvm.geometry.topology` and :func:`rmvm.geometry.roughness` of the input mesh
        (after ``max_vertices``, before hole filling).

    Raises
    ------
    SpectrumError
        When the mesh is too small for ``n_eigs`` or no solver produced a valid spectrum.
    MeshError
        When ``mesh`` is not a :class:`Mesh` and its arrays fail the validation.
    TypeError
        When ``mesh`` is none of the accepted types.
    ValueError
        For invalid settings (:class:`SpectrumSettings`).
    """
    mesh = as_mesh(mesh)
    settings = resolve_settings(settings, overrides)
    mesh = limit_vertices(mesh, settings.max_vertices)
    n_eigs = settings.n_eigs
    where = mesh.source or "<array>"
    n = mesh.n_vertices
    if n < n_eigs + 2:
        raise SpectrumError(
            f"{where}: has {n} vertices, a spectrum of {n_eigs} eigenpairs needs at least "
            f"{n_eigs + 2}"
        )
    faces = np.asarray(mesh.faces)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    facts = mesh_info(mesh)  # of the input, before any hole is filled
    n_loops = 0
    if settings.fill_holes:
        vertices, faces, n_loops = geometry.fill_holes(vertices, faces)
    if settings.normalize:
        vertices = _normalized(vertices, faces, where)
    op = compute_laplacian(settings.laplacian, vertices, faces,
                           **dict(settings.laplacian_params))
    # One BLAS thread for the whole solve (the eigensolver, the validation products, the
    # mass-orthonormalisation): the last bits of a product depend on how BLAS splits it
    # over threads, and a spectrum must not depend on the process that computed it (a
    # worker of --jobs or Dask runs with one thread). It is also faster: ARPACK's
    # reorthogonalisation is many small BLAS-2 calls (benchmarks/speed-2026-12-13.md, "Summary",
    # eigensolver), and the validation multiplies (n, p) by (p, n) matrices, 0.16 s each on
    # two threads of a busy 2-core machine against 1 ms on one (benchmarks/startup.md).
    with threadpool_limits(limits=1, user_api="blas"):
        evals, evecs, info = _solve(op.stiffness, op.mass, n_eigs + 1, where)
    info["operator_params"] = op.params
    lam0 = float(evals[0])
    if not (abs(lam0) <= 1e-6 * max(abs(float(evals[1])), 1e-300) + 1e-8):
        logger.warning("%s: first eigenvalue %.3g is not ~0 (lambda_1 = %.3g)", where,
                       lam0, evals[1])
    evals, evecs = evals[1:], evecs[:, 1:]
    # A second ~0 eigenvalue (a disconnected mesh) is rounding-level, of either sign: a
    # positive 1e-13 next to lambda_p ~ 1e2 must be refused too, not only values <= 0.
    if np.any(evals <= 1e-8 * abs(float(evals[-1]))) or not np.all(np.isfinite(evals)):
        raise SpectrumError(
            f"{where}: zero (to rounding), negative or non-finite eigenvalues {evals[:3]}...; "
            "the mesh may be disconnected or degenerate (run `rmvm check`)"
        )
    mass = np.asarray(op.mass, dtype=np.float64)
    filled_area = 0.0
    if n_loops:
        areas = geometry.face_areas(vertices, faces)
        filled_area = float(areas[mesh.n_faces:].sum() / areas.sum())
    if len(vertices) > n:  # drop the patches' centres (appended after the input's vertices)
        evecs, mass, vertices = evecs[:n], mass[:n], vertices[:n]
        with threadpool_limits(limits=1, user_api="blas"):
            evecs = _mass_orthonormalize(evecs, mass, symmetric=True)
    evecs = apply_sign_rule(evecs, mass)
    return Spectrum(
        eigenvalues=evals,
        eigenvectors=np.ascontiguousarray(evecs),
        mass=mass,
        order=farthest_point_order(vertices, min(settings.sample_size, n)),
        settings=settings.as_dict(),
        faces_digest=mesh.faces_digest(),
        source=mesh.source,
        info={**info, "lambda0": lam0, "filled_holes": n_loops, "filled_area": filled_area,
              **facts},
    )


def normalized_vertices(mesh: Mesh) -> np.ndarray:
    """Vertices centred at the area-weighted centroid and scaled to unit total area.

    Returns
    -------
    numpy.ndarray, shape (n_vertices, 3), float64
    """
    return _normalized(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces),
                       mesh.source or "<array>")


def _normalized(vertices: np.ndarray, faces: np.ndarray, where: str) -> np.ndarray:
    areas = geometry.vertex_areas(vertices, faces)
    total = float(areas.sum())
    if not total > 0:
        raise SpectrumError(f"{where}: mesh has zero area")
    centre = (areas[:, None] * vertices).sum(axis=0) / total
    return (vertices - centre) / np.sqrt(total)


def apply_sign_rule(eigenvectors: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Flip eigenvector signs by the deterministic, order-free rule of the module docstring.

    Parameters
    ----------
    eigenvectors : numpy.ndarray, shape (n_vertices, p)
    mass : numpy.ndarray, shape (n_vertices,)

    Returns
    -------
    numpy.ndarray, shape (n_vertices, p)
        A copy with each column multiplied by +1 or -1.
    """
    phi = np.array(eigenvectors, dtype=np.float64, copy=True)
    third = mass @ phi**3
    scale = mass @ np.abs(phi) ** 3
    weak = np.abs(third) <= 1e-6 * scale
    extreme = phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])]
    signs = np.where(weak, np.sign(extreme), np.sign(third))
    signs[signs == 0] = 1.0
    return phi * signs


def farthest_point_order(points: np.ndarray, k: int) -> np.ndarray:
    """Greedy farthest-point ordering of ``k`` of the points (Euclidean).

    Starts at the point farthest from the mean, so the order does not depend on how the
    points are numbered (up to exact ties).

    Parameters
    ----------
    points : numpy.ndarray, shape (n, d)
    k : int
        Number of points to order, ``1 <= k <= n``.

    Returns
    -------
    numpy.ndarray, shape (k,), int64
    """
    pts = np.asarray(points, dtype=np.float64)
    n = pts.shape[0]
    k = int(min(max(k, 1), n))
    order = np.empty(k, dtype=np.int64)
    first = int(np.argmax(np.einsum("ij,ij->i", pts - pts.mean(0), pts - pts.mean(0))))
    order[0] = first
    dist = np.einsum("ij,ij->i", pts - pts[first], pts - pts[first])
    # One contiguous array a coordinate and preallocated buffers: numpy's loops over rows
    # of three values cost about four times as much (same squared distances, summed in
    # the same order).
    columns = [np.ascontiguousarray(pts[:, j]) for j in range(pts.shape[1])]
    acc, term = np.empty(n), np.empty(n)
    for i in range(1, k):
        nxt = int(np.argmax(dist))
        order[i] = nxt
        acc.fill(0.0)
        for column in columns:
            np.subtract(column, column[nxt], out=term)
            np.multiply(term, term, out=term)
            np.add(acc, term, out=acc)
        np.minimum(dist, acc, out=dist)
    return order


def _solve(
    stiffness: sp.spmatrix, mass: np.ndarray, k: int, where: str
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Smallest ``k`` eigenpairs of ``S phi = lambda diag(mass) phi``, with fallbacks.

    Order of attempts: shift-invert Lanczos (ARPACK, SuperLU) at a small negative shift; the
    same at a larger shift (a factorisation that failed near 0 may succeed further away);
    a dense solve for meshes of at most :data:`DENSE_LIMIT` vertices; LOBPCG with a seeded
    start and a Jacobi preconditioner. Each result is validated (:func:`_validated`: count
    and shape, finite, no negative eigenvalue, residual small, null vector found,
    mass-orthogonal) before it is accepted; a rejected result, like a solver exception,
    leads to the next attempt, and when none is left a :class:`SpectrumError` names the
    mesh and every attempt's reason.
    """
    n = stiffness.shape[0]
    S = sp.csc_matrix(stiffness, dtype=np.float64)
    M = sp.diags(mass).tocsc()
    scale = float(abs(S.diagonal()).max() / max(mass.max(), 1e-300))
    attempts: list[tuple[str, Callable[[], tuple[np.ndarray, np.ndarray]]]] = []
    # A seeded start vector: ARPACK's own random start differs between processes, and
    # results must not depend on which worker computed them.
    v0 = np.random.default_rng(0).standard_normal(n)
    if n > k + 1 and n > SHIFT_INVERT_MIN_VERTICES:
        for shift in (-1e-6 * scale, -1e-2 * scale):
            attempts.append((f"shift-invert(sigma={shift:.3g})",
                             functools.partial(_shift_invert, S, M, k, shift, v0)))
    if n <= DENSE_LIMIT:
        attempts.append(("dense", lambda: scipy.linalg.eigh(
            S.toarray(), np.diag(mass), subset_by_index=(0, k - 1))))
    if n > k * 5:
        attempts.append(("lobpcg", lambda: _lobpcg(S, M, k)))
    errors = []
    for name, run in attempts:
        try:
            evals, evecs = run()
        except Exception as exc:  # noqa: BLE001 -- every solver failure leads to the next one
            logger.warning("%s: eigensolver %s failed (%s); trying the next", where, name, exc)
            errors.append(f"{name}: {exc}")
            continue
        evals, evecs, residual, problem = _validated(S, mass, scale, k, evals, evecs)
        if problem is None:
            evecs = _mass_orthonormalize(evecs, mass)
            return evals, evecs, {"solver": name, "residual": residual}
        logger.warning("%s: eigensolver %s gave an unusable result (%s); trying the next",
                       where, name, problem)
        errors.append(f"{name}: {problem}")
    raise SpectrumError(f"{where}: no eigensolver succeeded ({'; '.join(errors)})")


def _validated(
    S: sp.spmatrix, mass: np.ndarray, scale: float, k: int, evals: object, evecs: object
) -> tuple[np.ndarray, np.ndarray, float, str | None]:
    """A solver's result sorted ascending, its residual, and why it is unusable (or None).

    Rejected, in this order: a count or shape other than ``k`` eigenpairs of ``n`` entries;
    non-finite values; a negative eigenvalue (below ``-1e-8 * scale``, where ``scale`` is
    ``max S_jj / max a_j``, about the largest eigenvalue: ``S`` is positive semi-definite);
    a relative residual of ``1e-6`` or more; a smallest eigenvalue above ``1e-8 * scale``
    (the constant null vector of ``S`` was missed, so every index would be shifted by one);
    eigenvectors that are zero or not mass-orthogonal (``|cos| > 1e-6``: an eigenpair
    returned twice, another lost).
    """
    n = S.shape[0]
    evals = np.asarray(evals, dtype=np.float64)
    evecs = np.asarray(evecs, dtype=np.float64)
    if evals.ndim != 1 or evals.shape[0] != k:
        return evals, evecs, np.inf, f"{evals.size} eigenpairs, expected {k}"
    if evecs.shape != (n, k):
        return evals, evecs, np.inf, f"eigenvectors of shape {evecs.shape}, expected {(n, k)}"
    if not (np.all(np.isfinite(evals)) and np.all(np.isfinite(evecs))):
        return evals, evecs, np.inf, "non-finite values (NaN or inf) in the result"
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    tol = 1e-8 * scale
    if evals[0] < -tol:
        return evals, evecs, np.inf, (f"negative eigenvalue {evals[0]:.3g} of a positive "
                                      "semi-definite operator")
    residual = _residual(S, mass, evals, evecs)
    if not residual < 1e-6:
        return evals, evecs, residual, f"residual {residual:.2g}"
    if evals[0] > tol:
        return evals, evecs, residual, (f"smallest eigenvalue {evals[0]:.3g} is not ~0: the "
                                        "constant eigenvector was missed")
    gram = evecs.T @ (mass[:, None] * evecs)
    norms = np.sqrt(np.maximum(np.diag(gram), 0.0))
    if not np.all(norms > 0):
        return evals, evecs, residual, "zero eigenvector"
    cos = np.abs(gram / np.outer(norms, norms) - np.eye(k)).max()
    if not cos <= 1e-6:
        return evals, evecs, residual, (f"eigenvectors are not mass-orthogonal (|cos| up to "
                                        f"{cos:.2g}): an eigenpair repeated or lost")
    return evals, evecs, residual, None


def _shift_invert(
    S: sp.csc_matrix, M: sp.csc_matrix, k: int, sigma: float, v0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """ARPACK shift-invert Lanczos with ``S - sigma M`` factorised for a symmetric matrix.

    ``eigsh(..., sigma=...)`` left to itself factorises ``S - sigma M`` by SuperLU with the
    unsymmetric COLAMD ordering and partial pivoting. With ``sigma < 0`` the matrix is
    symmetric positive definite, so SuperLU runs in symmetric mode instead
    (:data:`SHIFT_INVERT_ORDERING` on ``A + A^T``, diagonal pivots): less fill and faster
    solves, the same eigenpairs to the solver's precision (measured in
    ``benchmarks/SPEED.md``). When that factorisation fails, ``eigsh`` factorises with its
    defaults as before.

    Parameters
    ----------
    S : scipy.sparse.csc_matrix, shape (n, n)
        Stiffness.
    M : scipy.sparse.csc_matrix, shape (n, n)
        Diagonal mass matrix.
    k : int
        Number of eigenpairs.
    sigma : float
        Shift (negative, so that ``S - sigma M`` is positive definite).
    v0 : numpy.ndarray, shape (n,)
        Seeded Lanczos start vector (results must not depend on the process).

    Returns
    -------
    evals : numpy.ndarray, shape (k,)
    evecs : numpy.ndarray, shape (n, k)
    """
    opinv = None
    try:
        lu = spla.splu(sp.csc_matrix(S - sigma * M), permc_spec=SHIFT_INVERT_ORDERING,
                       diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        opinv = spla.LinearOperator(S.shape, matvec=lu.solve, dtype=np.float64)
    except RuntimeError as exc:  # e.g. "Factor is exactly singular": eigsh tries its own
        logger.debug("symmetric-mode factorisation failed (%s); eigsh factorises", exc)
    # One BLAS thread: compute_spectrum runs the whole solve under threadpool_limits(1).
    return spla.eigsh(S, k=k, M=M, sigma=sigma, which="LM", v0=v0, OPinv=opinv,
                      maxiter=SHIFT_INVERT_MAXITER)


def _lobpcg(S: sp.spmatrix, M: sp.spmatrix, k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((S.shape[0], k))
    diag = S.diagonal()
    precond = sp.diags(1.0 / np.where(diag > 0, diag, 1.0))
    evals, evecs = spla.lobpcg(S, X, B=M, M=precond, largest=False, tol=1e-9, maxiter=2000)
    return evals, evecs


def _residual(S: sp.spmatrix, mass: np.ndarray, evals: np.ndarray, evecs: np.ndarray) -> float:
    """Largest relative residual ``|S x - lambda A x| / (|S| |x|)`` over the eigenpairs."""
    r = S @ evecs - (mass[:, None] * evecs) * evals
    norm_s = float(abs(S).sum(axis=1).max())
    denom = norm_s * np.linalg.norm(evecs, axis=0) + 1e-300
    return float(np.max(np.linalg.norm(r, axis=0) / denom))


def _mass_orthonormalize(evecs: np.ndarray, mass: np.ndarray, *,
                         symmetric: bool = False) -> np.ndarray:
    """Make ``evecs.T @ diag(mass) @ evecs = I`` (already true up to rounding for Lanczos).

    By the Cholesky factor of the Gram matrix (each column changes only by the earlier
    ones), or with ``symmetric`` by its inverse square root (Löwdin: the orthonormal basis
    nearest the columns, no column preferred).
    """
    gram = evecs.T @ (mass[:, None] * evecs)
    if symmetric:
        w, u = np.linalg.eigh(gram)
        return evecs @ ((u / np.sqrt(w)) @ u.T)
    chol = np.linalg.cholesky(gram)
    return np.linalg.solve(chol, evecs.T).T
