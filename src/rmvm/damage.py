"""Damage profiles: how a mesh's log-eigenvalues move when it is damaged.

A scan brings holes, missing parts, noise and parts glued together; each moves the
Laplace–Beltrami eigenvalues far more than the pose variation of a class does
(``experiments/RESULTS.md``, "Damaged meshes"). The default eigenvalue model
(``RMVMClassifier(eigen_model="damage")``) learns that movement from the training meshes
themselves: each training mesh gets a **damage profile**, the log-eigenvalue displacements

    ``d_c = log lambda(copy_c) - log lambda(working mesh)``,  ``c = 1 .. n_copies``

of ``n_copies`` damaged copies of it. The class models move their means by every
displacement of the training set (pooled over the classes,
:func:`rmvm.stats.fit_damage_mixture`). The damage is applied to the mesh as given (noise
amplitudes and welding radii are in its own edge lengths). By default
(``DamageSettings.n_vertices = 0``) the copy's spectrum is then computed with the very
settings of the mesh's own spectrum, at its resolution (``SpectrumSettings.max_vertices``
included), so a displacement is the one a damaged mesh scored at that resolution shows.
That matters: decimation smooths noise away and coarsens a cut. On faust_5k (eigenvalue
term, 32 copies, kernel width 4) profiles of copies decimated to 1000 vertices give
noise:5 79.3 mAP and partiality:4 86.7, full-resolution ones 99.0 and 92.7
(``experiments/RESULTS.md``, "Damage profiles at the resolution of the spectra"). With
``n_vertices > 0`` the copy is decimated to the working resolution instead
(:func:`working_mesh`, about ``n_vertices`` vertices for the whole mesh, by quadric
decimation) and compared with the clean mesh decimated the same way: cheaper eigensolves
for large meshes, at that cost in accuracy.

The kinds (uniform over :attr:`DamageSettings.kinds`, :mod:`rmvm.transforms`) and the
strengths (uniform in ``1..5``) of the copies are drawn by
``numpy.random.default_rng([seed, D])`` (``D`` the first 32 bits of the mesh digest): all
``n_copies`` kinds, then all strengths, so the draws depend on ``n_copies``. Copy ``c`` is
made with transform seed ``seed + 1 + c``. A profile depends on the mesh and the settings
only, so it is computed once per mesh and cached (:class:`rmvm.cache.SpectrumCache`, one
small ``.npz`` per mesh and settings).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rmvm._errors import RMVMError
from rmvm._npzio import read_npz, write_npz_atomic
from rmvm._version import __version__
from rmvm.cache import SpectrumCache, spectrum_key
from rmvm.mesh import Mesh, working_mesh
from rmvm.mesh_io import MeshLike, as_mesh, load_mesh
from rmvm.parallel import Backend, using
from rmvm.spectrum import SpectrumSettings, compute_spectrum
from rmvm.transforms import MAX_STRENGTH, apply_transform, parse_transform

__all__ = ["DAMAGE_KINDS", "PROFILE_PREFIX", "DamageSettings", "damage_profile", "damage_profiles",
           "working_mesh"]

logger = logging.getLogger(__name__)

#: The damage the default profile draws from (names of :data:`rmvm.transforms.TRANSFORMS`).
#: Not ``holes``: spectra are computed with holes filled (``SpectrumSettings.fill_holes``),
#: so a holes copy moves the spectrum little and its draw is better spent on the damage
#: that still does (experiments/RESULTS.md, "Hole filling").
DAMAGE_KINDS: tuple[str, ...] = ("partiality", "noise", "topology")
#: Cache entries of profiles are named ``PROFILE_PREFIX + <64 hex digits>.npz`` (spectra:
#: the 64 digits alone).
PROFILE_PREFIX = "damage-"
#: Bump when a profile's computation changes output (part of every cache key).
PROFILE_VERSION = 2  # 2: damage at full resolution, then decimated


@dataclass(frozen=True)
class DamageSettings:
    """How damage profiles are made (see the module docstring).

    Attributes
    ----------
    n_copies : int
        Damaged copies per mesh (at least 1).
    n_vertices : int
        Working resolution: with ``n_vertices > 0`` (at least 100) meshes with more
        vertices are decimated to about this many after they are damaged, and their clean
        spectrum is taken at that resolution too; 0 (default): copies keep the
        resolution of the mesh's own spectrum (the module docstring says why).
    kinds : tuple of str
        Transforms drawn from, uniformly.
    seed : int
        Non-negative.
    """

    n_copies: int = 32
    n_vertices: int = 0
    kinds: tuple[str, ...] = DAMAGE_KINDS
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low in (("n_copies", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) \
                    or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if isinstance(self.n_vertices, bool) or not isinstance(self.n_vertices, int) \
                or not (self.n_vertices == 0 or self.n_vertices >= 100):
            raise ValueError(f"n_vertices must be 0 or an integer >= 100, "
                             f"got {self.n_vertices!r}")
        kinds = tuple(str(k) for k in self.kinds)
        if not kinds:
            raise ValueError("kinds must name at least one transform")
        for kind in kinds:
            parse_transform(kind)  # unknown names fail here
        object.__setattr__(self, "kinds", kinds)

    def as_dict(self) -> dict:
        """JSON-able form (``kinds`` as a list)."""
        return {**dataclasses.asdict(self), "kinds": list(self.kinds)}


def _draws(mesh: Mesh, damage: DamageSettings) -> list[str]:
    rng = np.random.default_rng([damage.seed, int(mesh.digest()[:8], 16)])
    kinds = rng.integers(0, len(damage.kinds), size=damage.n_copies)
    levels = rng.integers(1, MAX_STRENGTH + 1, size=damage.n_copies)
    return [f"{damage.kinds[k]}:{lv}" for k, lv in zip(kinds, levels, strict=True)]


def damage_profile(mesh: MeshLike, settings: SpectrumSettings | None = None,
                   damage: DamageSettings | None = None) -> np.ndarray:
    """Log-eigenvalue displacements of damaged copies of ``mesh``.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh, meshio.Mesh or (vertices, faces)
        Anything :func:`rmvm.mesh_io.as_mesh` accepts.
    settings : SpectrumSettings, optional
        Of the spectra (operator, ``p``, normalisation); default ``SpectrumSettings()``.
    damage : DamageSettings, optional

    Returns
    -------
    numpy.ndarray, shape (n_copies, p)
        Row ``c``: ``log lambda_k(copy_c) - log lambda_k(working mesh)``, ``k = 1..p``
        (positive eigenvalues, null eigenvalue excluded as in :class:`Spectrum`); a row of
        NaN where a copy could not be made or solved (logged).
    """
    mesh = as_mesh(mesh)
    settings = settings or SpectrumSettings()
    damage = damage or DamageSettings()
    solve = settings.replace(sample_size=1)  # eigenvalues only: no farthest-point order
    base = working_mesh(mesh, damage.n_vertices)
    ref = np.log(compute_spectrum(base, solve).eigenvalues)
    out = np.full((damage.n_copies, settings.n_eigs), np.nan)
    for c, spec in enumerate(_draws(mesh, damage)):
        try:
            # damage at full resolution (noise and welding radii are in edge lengths of
            # the mesh as given), then down to the working mesh's edge length
            copy = apply_transform(mesh, spec, seed=damage.seed + 1 + c)
            target = damage.n_vertices * len(copy.vertices) / len(mesh.vertices)
            copy = working_mesh(copy, int(round(target)))
            out[c] = np.log(compute_spectrum(copy, solve).eigenvalues) - ref
        except (RMVMError, ValueError) as exc:
            logger.info("%s: damaged copy %d (%s) left out: %s", mesh.source, c, spec, exc)
    return out


def _profile_key(mesh: Mesh, settings: SpectrumSettings, damage: DamageSettings) -> str:
    record = {"spectrum": spectrum_key(mesh, settings), "damage": damage.as_dict(),
              "version": __version__, "profile_version": PROFILE_VERSION}
    return PROFILE_PREFIX + hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def damage_profiles(paths: Sequence[str | os.PathLike], settings: SpectrumSettings | None = None,
                    damage: DamageSettings | None = None, *,
                    cache: SpectrumCache | None = None, n_jobs: int = 1,
                    progress: bool = False, backend: Backend | None = None
                    ) -> list[np.ndarray | None]:
    """:func:`damage_profile` of each file, cached, in parallel.

    Parameters
    ----------
    paths : sequence of path-like
    settings, damage : optional
        As :func:`damage_profile`.
    cache : SpectrumCache, optional
        Profiles are stored next to the spectra (files ``damage-*.npz``).
    n_jobs : int
    progress : bool
        A progress bar on standard error (``"damage profiles"``).
    backend : rmvm.parallel.Backend, optional

    Returns
    -------
    list of numpy.ndarray (n_copies, p) or None
        ``None`` where the file could not be read (the spectra step reports why).
    """
    settings = settings or SpectrumSettings()
    damage = damage or DamageSettings()
    job = {"settings": settings, "damage": damage,
           "cache_dir": str(cache.directory) if cache is not None else None}
    with using(backend, n_jobs) as runner:
        return runner.map(_profile_task, [(str(p), job) for p in paths],
                          desc="damage profiles", progress=progress, unit="mesh")


def _profile_task(path: str, job: dict) -> np.ndarray | None:
    settings, damage = job["settings"], job["damage"]
    try:
        mesh = load_mesh(path, min_vertices=settings.n_eigs + 2)
    except RMVMError:
        return None
    cache = SpectrumCache(job["cache_dir"]) if job["cache_dir"] else None
    entry = cache.path(_profile_key(mesh, settings, damage)) if cache else None
    if entry is not None and entry.is_file():
        try:
            arrays, _ = read_npz(entry)
            arr = np.asarray(arrays["profile"], dtype=np.float64)
            if arr.shape == (damage.n_copies, settings.n_eigs):
                return arr
        except (ValueError, KeyError) as exc:
            logger.warning("cache entry %s is unreadable (%s); recomputing", entry, exc)
    profile = damage_profile(mesh, settings, damage)
    if entry is not None:
        write_npz_atomic(entry, {"profile": profile},
                         {"damage": damage.as_dict(), "version": __version__})
    return profile
