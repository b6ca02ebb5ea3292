"""Other forms of the eigenvector term, scored offline on the dumps of ``weights.py``.

``weights.py --preset default --transform SPECS --dump F`` saves, for every split, the
eigenvalue term ``E`` of each test mesh against each class, the squared distances ``D2``
to each class centroid (of the clean test meshes and of each transformed test set), and
the fitted Gamma. This script scores ``E + V(D2)`` for several forms of ``V``, with the
same splits, posteriors and mAP as ``weights.py`` (``rmvm evaluate``'s): mAP / accuracy
per dump, and for a dump with transformed sets the mean mAP over those sets.

    python experiments/weights.py --dataset /tmp/cat/labels.csv --preset default \\
        --train-per-class 3 --repeats 10 --transform "" --dump /tmp/e18/cat.npz
    python experiments/weights.py --dataset ../shared/data/faust_5k/labels.csv \\
        --preset default --train-per-class 3 --repeats 10 --transform "" \\
        --dump /tmp/e18/faust3.npz
    python experiments/weights.py --dataset ../shared/data/faust_5k/labels.csv \\
        --preset default --transform "partiality:2,partiality:4,partiality:5,holes:4,\\
topology:5,scan:4,scan:5,partiality:2+noise:2" --dump /tmp/e18/faust-dmg.npz
    python experiments/gamma_tails.py cat=/tmp/e18/cat.npz f3=/tmp/e18/faust3.npz \\
        dmg=/tmp/e18/faust-dmg.npz

Forms (``w`` the weight, ``k, theta`` the Gamma's shape and scale, ``x = d^2``):

- ``gamma w``: ``w log Gamma(x; k, theta)``, the default's form (``w = 0.5``).
- ``beta w nu``: a Gamma whose rate is itself Gamma-distributed (a beta-prime density),
  ``w [(k - 1) log x - (k + nu) log(1 + x / (nu theta))]``: a power-law tail, the Gamma
  as ``nu -> inf``.
- ``contam w eps s``: ``w log((1 - eps) Gamma(x; k, theta) + eps Gamma(x; k, s theta))``,
  a broad outlier component.
- ``lognorm w``: ``w log`` of a log-normal density fitted to the training distances.
- ``gate whi wlo tau``: weight ``whi``, or ``wlo`` when the mesh's smallest distance to
  any centroid exceeds ``tau`` times the Gamma's mean.
- ``rel w``: ``-w x / min_c x_c``, the distances relative to the mesh's nearest centroid.

Findings: ``experiments/RESULTS.md``, "Categories: heavier tails and gates for the
eigenvector term".
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from rmvm.classifier import log_posteriors
from rmvm.evaluation.metrics import average_precision
from rmvm.stats import GammaFit

Form = Callable[[np.ndarray, dict], np.ndarray]


def load(path: str) -> tuple[list[dict], list[str]]:
    """The splits of a dump and the names of its test sets (``clean`` and the specs)."""
    d = np.load(path, allow_pickle=False)
    n = int(d["n_splits"])
    if n > 10:
        raise ValueError(f"{path}: {n} splits; the key names are unambiguous up to 10")
    sets = sorted({k[2:-1] for k in d.files if k.startswith("E_") and k.endswith("0")})
    splits = []
    for j in range(n):
        s = {k: d[f"{k}{j}"] for k in ("truth", "repeat", "gamma", "train_d2")}
        for name in sets:
            s["E_" + name], s["D2_" + name] = d[f"E_{name}{j}"], d[f"D2_{name}{j}"]
        splits.append(s)
    return splits, sets


def evaluate(splits: list[dict], name: str, form: Form) -> tuple[float, float]:
    """mAP and accuracy (%) of ``E + form(D2)`` on one test set, as weights.py computes
    them (posteriors with the uniform priors of the default classifier)."""
    aps: dict[int, list[float]] = {}
    hits: dict[int, list[bool]] = {}
    for s in splits:
        e, d2, truth = s["E_" + name], s["D2_" + name], s["truth"]
        keep = ~np.isnan(e).any(axis=1)  # transformed copies that failed
        score = e + form(d2, s)
        score = log_posteriors(score, np.zeros(score.shape[1]))[keep]
        truth = truth[keep]
        r = int(s["repeat"])
        hits.setdefault(r, []).extend(np.argmax(score, axis=1) == truth)
        for c in range(score.shape[1]):
            if (truth == c).any():
                aps.setdefault(r, []).append(average_precision(truth == c, score[:, c]))
    return (float(np.mean([100 * np.mean(v) for v in aps.values()])),
            float(np.mean([100 * np.mean(v) for v in hits.values()])))


def _per_class(fn: Callable[[np.ndarray, np.ndarray, dict], np.ndarray]) -> Form:
    return lambda d2, s: np.stack([fn(d2[:, c], s["gamma"][c], s)
                                   for c in range(d2.shape[1])], axis=1)


def gamma(w: float) -> Form:
    return _per_class(lambda x, g, s: w * GammaFit(*g).logpdf(x))


def beta(w: float, nu: float) -> Form:
    def f(x: np.ndarray, g: np.ndarray, s: dict) -> np.ndarray:
        k, th = g
        x = np.maximum(x, 1e-12)
        return w * ((k - 1) * np.log(x) - (k + nu) * np.log1p(x / (nu * th)))
    return _per_class(f)


def contam(w: float, eps: float, scale: float) -> Form:
    return _per_class(lambda x, g, s: w * np.logaddexp(
        np.log1p(-eps) + GammaFit(*g).logpdf(x),
        np.log(eps) + GammaFit(g[0], g[1] * scale).logpdf(x)))


def lognorm(w: float) -> Form:
    def f(x: np.ndarray, g: np.ndarray, s: dict) -> np.ndarray:
        t = np.log(np.maximum(s["train_d2"], 1e-12))
        lx = np.log(np.maximum(x, 1e-12))
        return w * (-0.5 * ((lx - t.mean()) / t.std(ddof=1)) ** 2 - lx)
    return _per_class(f)


def gate(whi: float, wlo: float, tau: float) -> Form:
    def f(d2: np.ndarray, s: dict) -> np.ndarray:
        far = np.nanmin(d2, axis=1) / np.prod(s["gamma"][0]) > tau
        return np.where(far, wlo, whi)[:, None] * gamma(1.0)(d2, s)
    return f


def rel(w: float) -> Form:
    return lambda d2, s: -w * d2 / np.nanmin(d2, axis=1, keepdims=True)


FORMS: list[tuple[str, Form]] = (
    [(f"gamma {w:g}", gamma(w)) for w in (0, 0.5, 1, 2, 4)]
    + [(f"beta {w:g} {nu:g}", beta(w, nu)) for w in (1, 2, 4) for nu in (1, 2, 5)]
    + [(f"contam {w:g} {e:g} {sc:g}", contam(w, e, sc)) for w in (1, 2, 4)
       for e, sc in ((0.05, 4), (0.01, 4), (0.05, 10))]
    + [(f"lognorm {w:g}", lognorm(w)) for w in (1, 2, 4)]
    + [(f"gate {h:g} {lo:g} {t:g}", gate(h, lo, t)) for h in (2, 4)
       for lo, t in ((0.5, 1.5), (0.5, 2), (0.5, 2.5), (0.5, 3), (0, 2))]
    + [(f"rel {w:g}", rel(w)) for w in (0.5, 1, 2, 4)]
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dumps", nargs="+", help="NAME=PATH of weights.py --transform dumps")
    args = parser.parse_args()
    dumps = {}
    for item in args.dumps:
        name, _, path = item.partition("=")
        dumps[name] = load(path)
    head = []
    for name, (_, sets) in dumps.items():
        damaged = [s for s in sets if s != "clean"]
        head.append(f"{name} clean" + (f" | {name}: mean of {len(damaged)} sets"
                                       f" ({', '.join(damaged)})" if damaged else ""))
    print("| form | " + " | ".join(head) + " |")
    print("|---|" + "---|" * sum(1 + (len(s) > 1) for _, s in dumps.values()))
    for label, form in FORMS:
        cells = []
        for splits, sets in dumps.values():
            m, a = evaluate(splits, "clean", form)
            cells.append(f"{m:.2f} / {a:.2f}")
            damaged = [evaluate(splits, s, form)[0] for s in sets if s != "clean"]
            if damaged:
                cells.append(f"{np.mean(damaged):.1f} ({' '.join(f'{m:.1f}' for m in damaged)})")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
