"""Content-keyed on-disk store of spectra.

An entry's key is the SHA-256 of the mesh content (vertices and faces after validation),
the full spectrum settings (operator, its parameters, ``p``, normalisation), the sample
length, the package version, the implementation version of the operator
(:data:`rmvm.laplacian.IMPLEMENTATION_VERSION`) and the version of the spectrum pipeline
(:data:`SPECTRUM_VERSION`: eigensolve, normalisation, sign rule, sample order) and, with
``fill_holes``, of the hole filling (:data:`FILL_VERSION`), so a change of any of them is a
miss, never a stale hit. Bump those versions when a code change alters
the numbers an operator or the pipeline produces for the same input.
Entries are written atomically (:mod:`rmvm._npzio`): an interrupted run leaves either a
complete entry or none. A corrupt entry is logged, ignored and overwritten.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import platformdirs

from rmvm._npzio import read_npz
from rmvm._version import __version__
from rmvm.laplacian import implementation_version
from rmvm.mesh import Mesh
from rmvm.spectrum import Spectrum, SpectrumSettings, spectrum_from_record

logger = logging.getLogger(__name__)

#: Version of what :func:`rmvm.spectrum.compute_spectrum` does around the operator
#: (normalisation, eigensolver and its acceptance checks, mass-orthonormalisation, sign
#: rule, farthest-point order). Part of every key: bump it when any of them changes output.
SPECTRUM_VERSION = 2  # 2: symmetric-mode SuperLU shift-invert, validated results
#: Version of the hole filling (:func:`rmvm.geometry.fill_holes`), in the keys of spectra
#: computed with ``fill_holes`` only (so the keys of ``fill_holes=False`` never change).
#: 2: an edge between faces of opposite windings is not boundary, and slits stay open.
FILL_VERSION = 2


def default_cache_dir() -> Path:
    """The user's cache folder for rmvm (``RMVM_CACHE_DIR`` overrides it)."""
    env = os.environ.get("RMVM_CACHE_DIR")
    return Path(env) if env else Path(platformdirs.user_cache_dir("rmvm")) / "spectra"


def spectrum_key(mesh: Mesh, settings: SpectrumSettings) -> str:
    """Cache key of the spectrum of ``mesh`` computed with ``settings``.

    Parameters
    ----------
    mesh : Mesh
        The mesh whose content is hashed.
    settings : SpectrumSettings
        Its recorded dictionary (:meth:`~rmvm.spectrum.SpectrumSettings.as_dict`) and its
        ``sample_size`` are hashed.

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    record = {"mesh": mesh.digest(), "settings": settings.as_dict(),
              "sample_size": settings.sample_size, "version": __version__,
              "operator_version": implementation_version(settings.laplacian),
              "spectrum_version": SPECTRUM_VERSION,
              **({"fill_version": FILL_VERSION} if settings.fill_holes else {})}
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def derived_key(key: str, token: str) -> str:
    """Cache key of what a named mesh hook (``token``) makes of the mesh of ``key``
    (:class:`rmvm.transforms.TransformHook`); 64 hexadecimal digits."""
    return hashlib.sha256(f"{key}|{token}".encode()).hexdigest()


class SpectrumCache:
    """A folder of spectra, one ``<key>.npz`` file per entry.

    Parameters
    ----------
    directory : path-like, optional
        Defaults to :func:`default_cache_dir`.
    """

    def __init__(self, directory: str | os.PathLike | None = None) -> None:
        self.directory = Path(directory) if directory is not None else default_cache_dir()

    def path(self, key: str) -> Path:
        """File of an entry (two-level fan-out keeps folders small)."""
        return self.directory / key[:2] / f"{key}.npz"

    def get(self, key: str) -> Spectrum | None:
        """The cached spectrum, or ``None`` on a miss or a corrupt entry."""
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            arrays, meta = read_npz(path)
            return spectrum_from_record(arrays, meta)
        except (ValueError, KeyError, TypeError) as exc:
            logger.warning("cache entry %s is unreadable (%s); recomputing", path, exc)
            return None

    def put(self, key: str, spectrum: Spectrum) -> Path:
        """Store a spectrum atomically (:meth:`Spectrum.to_npz`); returns the entry's path."""
        return spectrum.to_npz(self.path(key))

