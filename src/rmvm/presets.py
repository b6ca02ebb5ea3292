"""Named sets of choices: the paper's, and the best measured one (the default).

A preset is a set of :class:`~rmvm.classifier.RMVMClassifier` parameter values over the
classifier's defaults (:data:`DEFAULTS`; the spectrum ones are
:class:`~rmvm.spectrum.SpectrumSettings`'s); anything given explicitly (a keyword argument,
a command-line option) overrides it. :func:`preset_params` applies one::

    clf = RMVMClassifier(**preset_params("paper", n_eigs=30))
    spectra = compute_spectra(paths, clf.spectrum_settings(), cache=SpectrumCache())

- ``paper``: what Gasparetto & Torsello describe (docs/method.md §6): the Belkin–Sun–Wang
  heat-kernel operator with the authors' ``t = mean_edge^2`` and ``rho = 3`` on the mesh
  as given (holes left open, ``fill_holes=False``: the paper fills none, and the fan that
  closes a large cut puts its centre farther than the kernel's cut-off from every other
  vertex, which disconnects the operator), ``p = 20``, per-class independent log-normal
  eigenvalues, and the plain sum of the Gamma and log-normal log-densities. Matching is
  the sampled strategy: the paper's dense assignment over every vertex
  (``matching="exact"``) is impractical at 5k vertices and separated the measured pairs no
  better (``benchmarks/speed-2026-12-13.md``, "Summary", matching).
- ``default``: the classifier's defaults, which are the best measured choices
  (``benchmarks/results/presets.md``, ``benchmarks/results/transforms.md``): the
  cotangent operator on the mesh with its holes filled, ``p = 20``; the ``damage``
  eigenvalue model (docs/method.md §3.7 and §3.9): class means with a pooled, shrunk covariance
  (:func:`rmvm.stats.fit_pooled_lognormal`), in a mixture with the same Gaussians moved by
  the displacements of 32 damaged copies of every training mesh, made at the resolution
  of the spectra, with a kernel 4 times as wide (:mod:`rmvm.damage`;
  ``experiments/RESULTS.md``, "Damage profiles at the resolution of the spectra"); one
  Gamma of the squared distances pooled over the classes, and the Gamma term at weight
  0.5 (``experiments/weights.py``; ``experiments/RESULTS.md``, "Weight of the eigenvector
  (Gamma) term"); and the ``refined`` matching: the sampled strategy's rotation refined
  by closest points on 1000 farthest-point vertices, chosen because its full-resolution
  assignment objective meets the bound of staying within 1 % of the exact strategy's
  (median over the measured pairs), which the sampled strategy's does not on tosca_5k,
  at the same evaluation mAP (``benchmarks/speed-2026-12-13.md``, "Summary" and "Refined
  strategy (the default since issue 4)"; ``experiments/RESULTS.md``, "Default matching:
  refined instead of sampled").
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from rmvm.spectrum import SpectrumSettings

#: Every :class:`~rmvm.classifier.RMVMClassifier` parameter -> its default (the ``default``
#: preset), as plain data: the values of the classifier's signature, restated here so that
#: the command line can show and apply them without importing the classifier, which imports
#: scikit-learn (seconds: ``benchmarks/startup.md``). ``tests/test_presets.py`` checks that
#: the two agree.
DEFAULTS: Mapping[str, object] = MappingProxyType({
    "laplacian": SpectrumSettings.laplacian, "n_eigs": SpectrumSettings.n_eigs,
    "laplacian_params": None, "max_vertices": None,
    "fill_holes": SpectrumSettings.fill_holes,
    "matching": "refined", "n_samples": 300, "match_iter": 5, "n_refine": 1000,
    "refine_iter": 10, "terms": "both", "correspondence": True, "fit_iter": 20,
    "min_sigma": 1e-2, "priors": "uniform", "eigen_model": "damage", "shrinkage": None,
    "pooling": None, "gamma_model": "pooled", "vector_weight": "auto", "damage_copies": 32,
    "damage_vertices": 0, "damage_bandwidth": 4.0, "damage_weight": 0.5,
    "cascade": 1e-3, "n_jobs": 1, "backend": None,
})

#: Preset name -> the parameter values it sets over the classifier's defaults (names as in
#: RMVMClassifier and the CLI). ``default`` sets none: it is the defaults.
PRESETS: dict[str, dict[str, object]] = {
    "default": {},
    "paper": {"laplacian": "belkin", "fill_holes": False, "eigen_model": "lognormal",
              "gamma_model": "class", "vector_weight": 1.0, "matching": "sampled"},
}


def preset(name: str) -> dict[str, object]:
    """The parameter values a preset sets over the classifier's defaults (a copy).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return dict(PRESETS[name])


def preset_params(name: str = "default", **explicit: object) -> dict[str, object]:
    """Every :class:`~rmvm.classifier.RMVMClassifier` parameter under a preset.

    The classifier's defaults (:data:`DEFAULTS`), the preset's values over them, the
    ``explicit`` values over those (``None`` included: it is a value, e.g.
    ``shrinkage=None`` for Ledoit-Wolf). Imports nothing: the command line builds its help
    texts from it.

    Parameters
    ----------
    name : str
        A key of :data:`PRESETS`.
    **explicit
        Classifier parameters that override the preset.

    Returns
    -------
    dict
        Parameter name -> value, for ``RMVMClassifier(**params)``; its spectra are
        computed with ``RMVMClassifier(**params).spectrum_settings()``.

    Raises
    ------
    ValueError
        For an unknown preset, or a name that is not a classifier parameter.
    """
    values = preset(name)
    params = dict(sorted(DEFAULTS.items()))  # in the order of RMVMClassifier.get_params()
    unknown = sorted(set(explicit) - set(params))
    if unknown:
        raise ValueError(f"not RMVMClassifier parameters: {', '.join(unknown)}")
    return {**params, **values, **explicit}
