"""Per-vertex spectral signatures: heat kernel (Sun et al. 2009) and wave kernel (Aubry et
al. 2011), with their authors' time and energy grids.

Both are functions of a :class:`~rmvm.spectrum.Spectrum` (mass-orthonormal eigenvectors of
the unit-area mesh). The descriptor baselines (:mod:`rmvm.evaluation.baselines`) pool them
into one vector per mesh; :mod:`rmvm.correspond` uses the wave kernel signature as the
descriptors of its functional map.
"""

from __future__ import annotations

import numpy as np

from rmvm.spectrum import Spectrum

__all__ = ["heat_kernel_signature", "hks_times", "surface_area", "wave_kernel_signature",
           "wks_energies"]


def hks_times(lambda_min: float, lambda_max: float, n_times: int) -> np.ndarray:
    """Sun et al.'s time grid: ``n_times`` log-spaced times in ``[4 ln 10 / lambda_max,
    4 ln 10 / lambda_min]``.

    At the smallest time the highest kept mode has decayed to ``e^{-4 ln 10} = 1e-4``; at
    the largest the lowest non-trivial one has.

    Parameters
    ----------
    lambda_min, lambda_max : float
        Smallest and largest non-trivial eigenvalue, ``0 < lambda_min <= lambda_max``.
    n_times : int
        At least 1.

    Returns
    -------
    numpy.ndarray, shape (n_times,)
        Increasing.
    """
    if not 0 < lambda_min <= lambda_max:
        raise ValueError(f"need 0 < lambda_min <= lambda_max, got {lambda_min}, {lambda_max}")
    if n_times < 1:
        raise ValueError(f"n_times must be at least 1, got {n_times}")
    c = 4.0 * np.log(10.0)
    return np.geomspace(c / lambda_max, c / lambda_min, int(n_times))


def wks_energies(
    lambda_min: float, lambda_max: float, n_energies: int, sigma_scale: float = 7.0
) -> tuple[np.ndarray, float]:
    """Aubry et al.'s log-energy grid and bandwidth.

    With ``delta = (log lambda_max - log lambda_min) / n_energies``, ``sigma =
    sigma_scale * delta`` (the paper's ``sigma = 7 delta``) and the energies are
    ``n_energies`` points linearly spaced in ``[log lambda_min + 2 sigma,
    log lambda_max - 2 sigma]`` (the paper's margins, which keep every band inside the
    sampled part of the spectrum). This is the rule of the authors' released code.

    Parameters
    ----------
    lambda_min, lambda_max : float
        ``0 < lambda_min < lambda_max``.
    n_energies : int
        Must exceed ``4 * sigma_scale`` (29 for the default), or the margins leave no
        room.
    sigma_scale : float
        Bandwidth in units of ``delta``.

    Returns
    -------
    energies : numpy.ndarray, shape (n_energies,)
    sigma : float
    """
    if not 0 < lambda_min < lambda_max:
        raise ValueError(f"need 0 < lambda_min < lambda_max, got {lambda_min}, {lambda_max}")
    if sigma_scale <= 0:
        raise ValueError(f"sigma_scale must be positive, got {sigma_scale}")
    if n_energies <= 4 * sigma_scale:
        raise ValueError(f"n_energies must exceed 4 * sigma_scale = {4 * sigma_scale:g}, "
                         f"got {n_energies}")
    lo, hi = np.log(lambda_min), np.log(lambda_max)
    sigma = float(sigma_scale * (hi - lo) / n_energies)
    return np.linspace(lo + 2 * sigma, hi - 2 * sigma, int(n_energies)), sigma


def heat_kernel_signature(
    spectrum: Spectrum, times: np.ndarray, *, include_constant: bool = True
) -> np.ndarray:
    """Per-vertex heat kernel signature ``h_t(x) = sum_i exp(-lambda_i t) phi_i(x)^2``.

    The sum runs over the spectrum's eigenpairs (mass-orthonormal eigenvectors, so this is
    the heat kernel ``k_t(x, x)`` of the unit-area surface truncated to ``p`` modes).

    Parameters
    ----------
    spectrum : Spectrum
    times : array_like, shape (n_times,)
        Positive.
    include_constant : bool
        Add the constant mode ``lambda_0 = 0``, ``phi_0 = 1 / sqrt(area)``, whose term is
        ``1 / area`` at every vertex (1 on a unit-area mesh; :func:`surface_area`). It is
        part of the heat kernel (the spectrum drops it only because it carries no shape
        information), keeps
        ``h_t >= 1 / area > 0`` so its log is well defined, and is the large-time limit.

    Returns
    -------
    numpy.ndarray, shape (n_vertices, n_times)
    """
    t = np.asarray(times, dtype=np.float64)
    decay = np.exp(-np.outer(spectrum.eigenvalues, t))  # (p, T)
    h = (spectrum.eigenvectors**2) @ decay
    if include_constant:
        h += 1.0 / surface_area(spectrum)
    return h


def surface_area(spectrum: Spectrum) -> float:
    """Area of the surface the spectrum describes: 1 for a normalised one (unit area),
    otherwise the sum of its vertex areas.

    With holes filled (:class:`rmvm.spectrum.SpectrumSettings` ``fill_holes``), that
    surface is the closed one: a normalised spectrum's ``mass`` then sums to a little less
    than 1 (the patches' centres are dropped), but the constant mode of the closed surface
    is still ``1 / sqrt(1)``.
    """
    if spectrum.settings.get("normalize", False):
        return 1.0
    return float(spectrum.mass.sum())


def wave_kernel_signature(
    spectrum: Spectrum, energies: np.ndarray, sigma: float
) -> np.ndarray:
    """Per-vertex wave kernel signature.

    ``wks(x, e) = sum_i phi_i(x)^2 f_e(lambda_i) / sum_i f_e(lambda_i)`` with
    ``f_e(lambda) = exp(-(e - log lambda)^2 / (2 sigma^2))``, over the spectrum's
    non-trivial eigenpairs (the constant mode has ``log 0 = -inf`` and no band reaches it).
    Because the eigenvectors are mass-orthonormal, ``sum_x mass(x) wks(x, e) = 1`` for
    every energy: the mass-weighted mean of each column is 1.

    Parameters
    ----------
    spectrum : Spectrum
    energies : array_like, shape (n_energies,)
        Log-energies.
    sigma : float
        Positive bandwidth.

    Returns
    -------
    numpy.ndarray, shape (n_vertices, n_energies)
    """
    e = np.asarray(energies, dtype=np.float64)
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    z = (e[None, :] - np.log(spectrum.eigenvalues)[:, None]) / sigma  # (p, E)
    # Shift each column by its largest exponent before normalising (no underflow to 0/0).
    expo = -0.5 * z**2
    weights = np.exp(expo - expo.max(axis=0, keepdims=True))
    weights /= weights.sum(axis=0, keepdims=True)
    return (spectrum.eigenvectors**2) @ weights
