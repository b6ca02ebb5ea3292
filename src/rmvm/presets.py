"""Named sets of choices: the paper's, and the best measured one (the default).

A preset fixes the operator, ``p``, the eigenvalue model and the weight of the eigenvector
term; anything given explicitly (a keyword argument, a command-line option) overrides it.

- ``paper``: what Gasparetto & Torsello describe (METHOD.md): the Belkin–Sun–Wang
  heat-kernel operator with the authors' ``t = mean_edge^2`` and ``rho = 3``, ``p = 20``,
  per-class independent log-normal eigenvalues, and the plain sum of the Gamma and
  log-normal log-densities. Matching is the sampled strategy: the paper's dense assignment
  over every vertex (``matching="exact"``) takes minutes per 5k-vertex pair here and
  measured no better (``benchmarks/SPEED.md``).
- ``default``: the best measured choices (``benchmarks/RESULTS.md``): the cotangent
  operator, ``p = 20``, the pooled, shrunk covariance of the log-eigenvalues
  (:func:`rmvm.stats.fit_pooled_lognormal`), one Gamma of the squared distances pooled
  over the classes, and the Gamma term at weight 0.5 (``benchmarks/weights.py``: on
  faust_5k with 3 training meshes per class, weights 0.25-0.5 scored best, by 0.07 mAP
  over 0; a per-class Gamma at weight 1 cost up to 9 mAP there), and the ``refined``
  matching: the sampled strategy's rotation refined by closest points on 1000
  farthest-point vertices, whose full-resolution assignment objective is within 1% of
  the exact strategy's (median on faust_5k and tosca_5k pairs; the sampled strategy's
  is 1.15% below on tosca_5k) at the same evaluation mAP (``benchmarks/SPEED.md``).
"""

from __future__ import annotations

#: Preset name -> parameter values (names as in RMVMClassifier and the CLI).
PRESETS: dict[str, dict[str, object]] = {
    "default": {"laplacian": "cotangent", "n_eigs": 20, "eigen_model": "pooled",
                "gamma_model": "pooled", "vector_weight": 0.5, "matching": "refined",
                "n_samples": 300},
    "paper": {"laplacian": "belkin", "n_eigs": 20, "eigen_model": "lognormal",
              "gamma_model": "class", "vector_weight": 1.0, "matching": "sampled",
              "n_samples": 300},
}


def preset(name: str) -> dict[str, object]:
    """The parameter values of a preset (a copy).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return dict(PRESETS[name])
