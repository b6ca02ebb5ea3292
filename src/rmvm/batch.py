"""Spectra of many mesh files: cache look-up, parallel eigensolves, per-file failures.

One bad file never loses the others' results: each failure is recorded with its file and
reason in :attr:`BatchResult.failures`, and the caller decides whether it is fatal.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rmvm._errors import RMVMError
from rmvm.cache import SpectrumCache, derived_key, spectrum_key
from rmvm.mesh import Mesh
from rmvm.mesh_io import load_mesh
from rmvm.parallel import Backend, using
from rmvm.spectrum import (
    MESH_INFO,
    Spectrum,
    SpectrumSettings,
    compute_spectrum,
    resolve_settings,
    with_mesh_info,
)

logger = logging.getLogger(__name__)


@dataclass
class BatchResult:
    """Spectra of a list of files, in input order.

    Attributes
    ----------
    spectra : list of Spectrum or None
        ``None`` where the file failed.
    failures : dict of int to str
        Index into the input list -> ``"path: reason"``.
    n_cached : int
        How many spectra came from the cache.
    """

    spectra: list[Spectrum | None]
    failures: dict[int, str] = field(default_factory=dict)
    n_cached: int = 0

    @property
    def ok(self) -> list[int]:
        """Indices of the files that succeeded."""
        return [i for i, s in enumerate(self.spectra) if s is not None]


def compute_spectra(
    paths: Sequence[str | os.PathLike],
    settings: SpectrumSettings | None = None,
    *,
    cache: SpectrumCache | None = None,
    n_jobs: int = 1,
    progress: bool = False,
    components: str = "largest",
    mesh_hook: Callable[[Mesh], Mesh] | None = None,
    backend: Backend | None = None,
    desc: str = "spectra",
    **overrides: object,
) -> BatchResult:
    """Load each file and compute (or fetch from ``cache``) its spectrum.

    Parameters
    ----------
    paths : sequence of path-like
    settings : SpectrumSettings, optional
        Operator, ``p``, operator parameters, normalisation and sample length of every
        spectrum; default ``SpectrumSettings()``.
    cache : SpectrumCache, optional
        Look-ups and stores; ``None`` computes everything.
    n_jobs : int
        Worker processes (``1``: in this process) when ``backend`` is not given. Results do
        not depend on it.
    progress : bool
        Show a progress bar on standard error.
    components : {"largest", "refuse", "all"}
        Passed to :func:`rmvm.mesh_io.load_mesh`.
    mesh_hook : callable, optional
        Applied to each loaded mesh before its spectrum is computed (e.g. a seeded
        transformation, ``rmvm.transforms.TransformHook("noise:2")``); must be
        picklable when ``n_jobs > 1``. The cache key is taken from the mesh it returns,
        unless the hook has a ``token`` (str) and a ``source_of(mesh)`` method, as
        :class:`~rmvm.transforms.TransformHook` has: then from the input mesh and the
        token, so that a cached copy is not made again.
    backend : rmvm.parallel.Backend, optional
        Where the per-mesh tasks run (left open); overrides ``n_jobs``. Workers read the
        files from their paths and use the cache folder, so both must be reachable from
        every worker (a shared file system for a cluster).
    desc : str
        Label of the progress bar (e.g. ``"spectra [noise:2]"`` for a transformed set).
    **overrides
        Fields of :class:`~rmvm.spectrum.SpectrumSettings` replacing those of ``settings``,
        as in :func:`rmvm.spectrum.compute_spectrum`: ``compute_spectra(paths, n_eigs=8)``
        is ``compute_spectra(paths, SpectrumSettings(n_eigs=8))``.

    Returns
    -------
    BatchResult
    """
    settings = resolve_settings(settings, overrides)
    job = {"settings": settings, "components": components,
           "cache_dir": str(cache.directory) if cache is not None else None,
           "mesh_hook": mesh_hook}
    result = BatchResult(spectra=[None] * len(paths))
    with using(backend, n_jobs) as runner:
        outcomes = runner.map(_one, [(str(p), job) for p in paths], desc=desc,
                              progress=progress, unit="mesh")
    for i, outcome in enumerate(outcomes):
        _record(result, i, outcome)
    for i in sorted(result.failures):
        logger.info("failed: %s", result.failures[i])
    if result.failures:
        logger.warning("%d of %d meshes failed", len(result.failures), len(paths))
    return result


def _record(result: BatchResult, i: int, outcome: tuple) -> None:
    status, payload, cached = outcome
    if status == "ok":
        result.spectra[i] = payload
        result.n_cached += int(cached)
    else:
        result.failures[i] = payload


def _one(path: str, job: dict) -> tuple[str, Spectrum | str, bool]:
    """Worker: ``("ok", spectrum, from_cache)`` or ``("error", "path: reason", False)``."""
    settings = job["settings"]
    try:
        mesh = load_mesh(path, components=job["components"], min_vertices=settings.n_eigs + 2)
        cache = SpectrumCache(job["cache_dir"]) if job["cache_dir"] else None
        hook = job["mesh_hook"]
        token = getattr(hook, "token", None)
        if cache is not None and isinstance(token, str):
            # a hook that names itself: look up by input mesh and hook, before making the copy
            key = derived_key(spectrum_key(mesh, settings), token)
            hit = cache.get(key)
            if hit is not None:
                hit = _completed(hit, lambda: hook(mesh), settings, cache, key)
                return "ok", dataclasses.replace(hit, source=hook.source_of(mesh)), True
            mesh = hook(mesh)
        else:
            if hook is not None:
                mesh = hook(mesh)
            key = spectrum_key(mesh, settings) if cache else ""
        if cache is not None:
            hit = cache.get(key)
            if hit is not None:  # same content may sit under another name
                hit = _completed(hit, lambda: mesh, settings, cache, key)
                return "ok", dataclasses.replace(hit, source=mesh.source), True
        spec = compute_spectrum(mesh, settings)
        if cache is not None:
            cache.put(key, spec)
        return "ok", spec, False
    except RMVMError as exc:
        msg = str(exc)
        return "error", msg if msg.startswith(path) else f"{path}: {msg}", False
    except Exception as exc:  # noqa: BLE001 -- one bad file must not stop the batch
        logger.debug("unexpected failure on %s", path, exc_info=True)
        return "error", f"{Path(path)}: unexpected {type(exc).__name__}: {exc}", False


def _completed(hit: Spectrum, make_mesh: Callable[[], Mesh], settings: SpectrumSettings,
               cache: SpectrumCache, key: str) -> Spectrum:
    """A cache hit with the mesh facts of :data:`rmvm.spectrum.MESH_INFO`: an entry written
    by an older rmvm gets them from its mesh (``make_mesh``, called only then) and is
    stored again, once."""
    if all(k in hit.info for k in MESH_INFO):
        return hit
    hit = with_mesh_info(hit, make_mesh(), settings)
    cache.put(key, hit)
    return hit
