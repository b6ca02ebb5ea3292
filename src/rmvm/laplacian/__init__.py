"""Discrete Laplace-Beltrami operators (one module each); see ``_base`` for the sign convention.

Sign convention: every operator returns ``LaplacianResult(stiffness=S, mass=a, ...)`` with
``S`` symmetric positive semi-definite with zero row sums and ``A = diag(a)`` the lumped
vertex areas, so ``A^{-1} S`` approximates ``-Delta`` and ``S phi = lambda A phi`` has
eigenvalues ``0 = lambda_0 <= lambda_1 <= ...`` (``l (l + 1)`` on the unit sphere).

Operators (:data:`OPERATORS`):

``"belkin"``
    Belkin-Sun-Wang heat-kernel operator, Euclidean distances (the paper's choice).
``"belkin-geodesic"``
    The same kernel over distances measured *along the surface* (radius-limited edge-graph
    Dijkstra, with a moment calibration of the zig-zag bias; or, with
    ``distance="chord"``, the chord lengths of the surface-near pairs): parts that touch in
    space are not coupled (see :mod:`rmvm.laplacian.belkin_geodesic`).
``"cotangent"``
    Cotangent / P1-FEM stiffness with lumped mass (on the intrinsic Delaunay triangulation
    for a mesh with near-degenerate triangles: :data:`rmvm.laplacian.cotangent.COT_LIMIT`).
``"intrinsic-delaunay"``
    Cotangent stiffness and lumped mass of the intrinsic Delaunay triangulation (tufted
    cover, mollified; Sharp & Crane 2020, the ``robust-laplacian`` package): the same
    metric as ``"cotangent"``, non-negative weights on any mesh, non-manifold ones included.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

import numpy as np

from rmvm.laplacian._base import LaplacianResult
from rmvm.laplacian.belkin import belkin_laplacian
from rmvm.laplacian.belkin_geodesic import belkin_geodesic_laplacian
from rmvm.laplacian.cotangent import cotangent_laplacian
from rmvm.laplacian.intrinsic import intrinsic_delaunay_laplacian

__all__ = [
    "IMPLEMENTATION_VERSION",
    "OPERATORS",
    "LaplacianResult",
    "belkin_geodesic_laplacian",
    "belkin_laplacian",
    "compute_laplacian",
    "cotangent_laplacian",
    "implementation_version",
    "intrinsic_delaunay_laplacian",
    "operator_parameters",
]

#: Operator name -> function ``f(vertices, faces, **params) -> LaplacianResult``.
OPERATORS: dict[str, Callable[..., LaplacianResult]] = {
    "belkin": belkin_laplacian,
    "belkin-geodesic": belkin_geodesic_laplacian,
    "cotangent": cotangent_laplacian,
    "intrinsic-delaunay": intrinsic_delaunay_laplacian,
}

#: Operator name -> version of its implementation. Bump an operator's number whenever a
#: change to its code changes the matrices it returns (for the same mesh and parameters):
#: the version is part of every spectra cache key, so old entries become misses instead
#: of stale hits.
IMPLEMENTATION_VERSION: dict[str, int] = {
    "belkin": 2,  # 2: vectorised assembly (rounding-level changes)
    "belkin-geodesic": 3,  # 3: per-patch Dijkstra, vectorised assembly
    "cotangent": 1,  # the fallback of 2026-12-18 changes no mesh it accepted before
    "intrinsic-delaunay": 1,
}


def implementation_version(name: str) -> int:
    """Implementation version of the operator ``name`` (see :data:`IMPLEMENTATION_VERSION`).

    Raises
    ------
    ValueError
        If ``name`` is not a key of :data:`OPERATORS`.
    """
    _lookup(name)
    return int(IMPLEMENTATION_VERSION[name])


def operator_parameters(name: str) -> tuple[str, ...]:
    """Names of the keyword parameters the operator ``name`` accepts (may be empty).

    Raises
    ------
    ValueError
        If ``name`` is not a key of :data:`OPERATORS`.
    """
    func = _lookup(name)
    return tuple(
        p.name
        for p in inspect.signature(func).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    )


def _lookup(name: str) -> Callable[..., LaplacianResult]:
    try:
        return OPERATORS[name]
    except (KeyError, TypeError):
        valid = ", ".join(repr(k) for k in OPERATORS)
        raise ValueError(f"unknown Laplacian operator {name!r}; valid names: {valid}") from None


def compute_laplacian(
    name: str, vertices: np.ndarray, faces: np.ndarray, **params: object
) -> LaplacianResult:
    """Build the Laplacian ``name`` of a mesh.

    Parameters
    ----------
    name : str
        One of ``"belkin"``, ``"belkin-geodesic"``, ``"cotangent"``,
        ``"intrinsic-delaunay"``.
    vertices : numpy.ndarray, shape (n_vertices, 3), float64
    faces : numpy.ndarray, shape (n_faces, 3), int64
    **params
        Operator parameters: ``t`` and ``rho`` for the Belkin operators, none for
        ``"cotangent"`` and ``"intrinsic-delaunay"``.

    Returns
    -------
    LaplacianResult

    Raises
    ------
    ValueError
        For an unknown ``name`` (the message lists the valid names), or a parameter the
        operator does not take (the message lists the ones it does take).
    """
    func = _lookup(name)
    accepted = operator_parameters(name)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        takes = ", ".join(repr(p) for p in accepted) if accepted else "no parameters"
        raise ValueError(
            f"Laplacian operator {name!r} does not take parameter(s) "
            f"{', '.join(repr(u) for u in unknown)}; it takes {takes}"
        )
    return func(vertices, faces, **params)
