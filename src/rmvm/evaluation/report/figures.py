"""Figures of scores: precision-recall, confusion, per-class AP, densities, correspondence.

Each ``plot_*`` function draws one PNG on an Agg figure (:mod:`._plotting`) and returns its
path; they are usable alone as well as through :func:`rmvm.evaluation.report.write_report`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rmvm.evaluation.report._plotting import _new_figure, _palette, _save, _tick_labels
from rmvm.evaluation.report.curves import STANDARD_RECALL_LEVELS, precision_recall_curves
from rmvm.evaluation.report.records import DensityExample, MethodSummary, QueryRecord

__all__ = [
    "plot_confusion",
    "plot_correspondence_curves",
    "plot_densities",
    "plot_per_class_ap",
    "plot_precision_recall",
]


def plot_precision_recall(
    path: str | Path,
    records: Sequence[QueryRecord],
    *,
    levels: np.ndarray = STANDARD_RECALL_LEVELS,
    colors: Mapping[str, Any] | None = None,
    title: str = "Precision-recall (class model as query)",
) -> Path:
    """Interpolated precision-recall curves, one per method, with a ±1 std band over repeats.

    Parameters
    ----------
    path : str or Path
        PNG to write (parent folders are created).
    records : sequence of QueryRecord
        All rankings of all methods and repeats.
    levels : array_like
        Recall levels (default 11 standard levels).
    colors : mapping of method to colour, optional
    title : str

    Returns
    -------
    Path
    """
    curves = precision_recall_curves(records, levels)
    if not curves:
        raise ValueError("no query with a relevant item: nothing to plot")
    colors = dict(_palette(list(curves))) | dict(colors or {})
    fig = _new_figure((6.4, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    for method, c in curves.items():
        col = colors[method]
        label = f"{method} (mAP {c.map:.1f}%)"
        if c.n_repeats > 1:
            label = f"{method} (mAP {c.map:.1f}%, {c.n_repeats} repeats)"
            ax.fill_between(c.levels, np.clip(c.precision - c.precision_std, 0, 1),
                            np.clip(c.precision + c.precision_std, 0, 1), color=col,
                            alpha=0.2, linewidth=0)
        ax.plot(c.levels, c.precision, "-o", color=col, markersize=3.5, linewidth=1.8,
                label=label)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("interpolated precision")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    return _save(fig, path)


def plot_confusion(path: str | Path, summary: MethodSummary) -> Path:
    """Confusion matrix: counts annotated, colours normalised per row (true class).

    Parameters
    ----------
    path : str or Path
    summary : MethodSummary

    Returns
    -------
    Path
    """
    counts = np.asarray(summary.confusion)
    C = counts.shape[0]
    if counts.shape != (C, C) or C != len(summary.classes):
        raise ValueError(f"confusion {counts.shape} does not match {len(summary.classes)} classes")
    rows = counts.sum(axis=1, keepdims=True)
    share = np.divide(counts, rows, out=np.zeros(counts.shape), where=rows > 0)
    cell = 0.42 if C <= 15 else 0.3 if C <= 50 else max(0.12, 15.0 / C)  # inches
    longest = max((len(c) for c in summary.classes), default=0)
    margin = 1.6 + 0.065 * min(longest, 30)  # room for tick labels
    side = max(4.5, cell * C + margin)
    fig = _new_figure((side + 1.1, side + 0.4))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0, interpolation="nearest")
    fs = 10.0 if C <= 15 else 8.0 if C <= 50 else 6.0
    if C <= 50:
        annotate_zeros = C <= 15  # otherwise empty cells stay blank
        for i, j in zip(*np.nonzero(counts if not annotate_zeros else np.ones_like(counts)),
                        strict=True):
            v = int(counts[i, j])
            ax.text(j, i, str(v), ha="center", va="center", fontsize=fs - 1.5,
                    color="white" if share[i, j] > 0.55 else ("#999999" if v == 0 else "black"))
    _tick_labels(ax, "x", summary.classes)
    _tick_labels(ax, "y", summary.classes)
    ax.tick_params(labelsize=fs)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class")
    ax.set_title(f"{summary.method}: confusion matrix\naccuracy "
                 f"{summary.accuracy:.1f} ± {summary.accuracy_std:.1f}%  "
                 f"({int(counts.sum())} tests)")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    cb.set_label("share of the true class's meshes")
    fig.tight_layout()
    return _save(fig, path)


def plot_per_class_ap(
    path: str | Path,
    summaries: Sequence[MethodSummary],
    *,
    colors: Mapping[str, Any] | None = None,
) -> Path:
    """Per-class average precision: grouped bars (one per method) with std error bars.

    Classes are the union over the summaries, in order of first appearance; a class a
    method did not evaluate has no bar for it.

    Parameters
    ----------
    path : str or Path
    summaries : sequence of MethodSummary
    colors : mapping of method to colour, optional

    Returns
    -------
    Path
    """
    if not summaries:
        raise ValueError("no method summary to plot")
    classes: list[str] = []
    for s in summaries:
        classes += [c for c in s.classes if c not in classes]
    C, M = len(classes), len(summaries)
    colors = dict(_palette([s.method for s in summaries])) | dict(colors or {})
    n_rows = -(-C // max(4, 40 // (M + 1)))  # many classes wrap onto several rows
    per_row = -(-C // n_rows)  # balanced rows
    cols = min(C, per_row)
    longest = max((len(c) for c in classes), default=0)
    label_h = 0.3 if longest <= 3 and cols <= 15 else 0.3 + 0.06 * min(longest, 30)
    width = min(max(6.4, 0.18 * cols * M + 0.35 * cols + 2.0), 16.0)
    fig = _new_figure((width, 0.9 + n_rows * (2.9 + label_h)), layout="constrained")
    axes = fig.subplots(n_rows, 1, squeeze=False)[:, 0]
    bar = 0.8 / M
    values = []
    for s in summaries:
        pos = {c: i for i, c in enumerate(s.classes)}
        ap = np.array([s.ap_per_class[pos[c]] if c in pos else np.nan for c in classes], float)
        std = np.array([s.ap_per_class_std[pos[c]] if c in pos else np.nan for c in classes],
                       float)
        values.append((ap, std))
    has_std = any(np.nan_to_num(std).any() for _, std in values)
    for r, ax in enumerate(axes):
        chunk = classes[r * per_row:(r + 1) * per_row]
        sl = slice(r * per_row, r * per_row + len(chunk))
        x = np.arange(len(chunk))
        for k, (s, (ap, std)) in enumerate(zip(summaries, values, strict=True)):
            ax.bar(x + (k - (M - 1) / 2) * bar, ap[sl], bar * 0.92,
                   yerr=np.nan_to_num(std[sl]), capsize=2 if cols * M <= 60 else 0,
                   color=colors[s.method], error_kw={"elinewidth": 0.8, "ecolor": "#333333"},
                   label=f"{s.method} (mAP {s.map:.1f}%)" if r == 0 else None)
        _tick_labels(ax, "x", chunk)
        ax.tick_params(axis="x", labelsize=9 if cols <= 20 else 8)
        ax.set_xlim(-0.6, cols - 0.4)
        ax.set_ylim(0, 105)
        ax.set_ylabel("AP (%)")
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    axes[-1].set_xlabel("class (model as query)")
    axes[0].set_title("Average precision per class" + (" (± std over repeats)" if has_std
                                                        else ""))
    fig.legend(loc="outside lower center", fontsize=9, ncols=min(M, 4), frameon=False)
    return _save(fig, path)


def plot_densities(
    path: str | Path, example: DensityExample, indices: Sequence[int] = (0, 1, 2)
) -> Path:
    """A class model's densities: Gamma of ``d^2`` (left), log-normals of eigenvalues (right).

    Training values are marked as rug ticks on the axis and as points on the curve.

    Parameters
    ----------
    path : str or Path
    example : DensityExample
    indices : sequence of int
        Eigenvalue indices (0-based; index 0 is ``lambda_1``); those beyond ``p`` are
        dropped.

    Returns
    -------
    Path
    """
    from scipy import stats

    mu = np.asarray(example.mu, dtype=np.float64).ravel()
    sigma = np.asarray(example.sigma, dtype=np.float64).ravel()
    lam = np.atleast_2d(np.asarray(example.train_eigenvalues, dtype=np.float64))
    d2 = np.asarray(example.train_distances, dtype=np.float64).ravel()
    idx = [int(i) for i in indices if 0 <= int(i) < mu.size]
    n = 1 + len(idx)
    fig = _new_figure((3.7 * n + 0.4, 3.6))
    axes = fig.subplots(1, n, squeeze=False)[0]

    # Gamma of d^2
    k, theta = float(example.gamma_shape), float(example.gamma_scale)
    g = stats.gamma(a=k, scale=theta)
    _density_panel(axes[0], g, _gamma_grid(g, k, d2), d2,
                   r"$d^2$ (squared eigenvector distance)",
                   f"Gamma of $d^2$: $k$={k:.3g}, $\\theta$={theta:.3g}", cap_at_zero=k < 1)
    axes[0].set_ylabel("density")
    axes[0].legend(fontsize=8, loc="upper right")

    for ax, i in zip(axes[1:], idx, strict=True):
        ln = stats.lognorm(s=float(sigma[i]), scale=math.exp(float(mu[i])))
        train = lam[:, i] if lam.shape[1] > i else np.array([])
        _density_panel(ax, ln, _lognormal_grid(ln, train), train, f"$\\lambda_{{{i + 1}}}$",
                       f"log-normal of $\\lambda_{{{i + 1}}}$: $\\mu$={mu[i]:.3g}, "
                       f"$\\sigma$={sigma[i]:.2g}")
    fig.suptitle(f"Class {example.label}: learnt densities and training values", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


_CURVE, _MARK = "#1f4e9a", "#d1495b"  # the density and the training values


def _gamma_grid(g: Any, k: float, d2: np.ndarray) -> np.ndarray:
    """400 points from 0 to the 0.999 quantile of ``g`` or past the largest ``d2``."""
    hi = float(g.ppf(0.999))
    if d2.size and np.isfinite(d2).any():
        hi = max(hi, 1.08 * float(np.nanmax(d2)))
    xs = np.linspace(0.0, hi, 400)
    xs[0] = 1e-6 * hi if k < 1 else 0.0
    return xs


def _lognormal_grid(ln: Any, train: np.ndarray) -> np.ndarray:
    """400 points over the central 99.9 % of ``ln`` widened to the training values."""
    lo, hi = float(ln.ppf(0.0005)), float(ln.ppf(0.9995))
    if train.size and np.isfinite(train).any():
        span = float(np.nanmax(train) - np.nanmin(train))
        lo = min(lo, float(np.nanmin(train)) - 0.05 * span)
        hi = max(hi, float(np.nanmax(train)) + 0.05 * span)
    return np.linspace(max(lo, 0.0), hi, 400)


def _density_panel(ax: Any, dist: Any, xs: np.ndarray, train: np.ndarray, xlabel: str,
                   title: str, cap_at_zero: bool = False) -> None:
    """One density curve over ``xs`` with the training values as dots and rug ticks."""
    ys = dist.pdf(xs)
    ax.plot(xs, ys, color=_CURVE, linewidth=2, label="learnt density")
    ax.fill_between(xs, ys, color=_CURVE, alpha=0.12, linewidth=0)
    train = train[np.isfinite(train)]
    if train.size:
        ax.plot(train, dist.pdf(train), "o", color=_MARK, markersize=4.5,
                markeredgecolor="white", markeredgewidth=0.6,
                label=f"training meshes (N={train.size})", zorder=3)
    top = float(np.nanmax(ys[np.isfinite(ys)])) if np.isfinite(ys).any() else 1.0
    if cap_at_zero:  # Gamma with shape < 1: pdf unbounded at 0
        inner = ys[(xs >= 0.03 * xs[-1]) & np.isfinite(ys)]
        top = float(inner.max()) if inner.size else top
    top = top if top > 0 else 1.0
    ax.set_ylim(-0.09 * top, 1.15 * top)
    if train.size:
        ax.plot(train, np.full(train.size, -0.045 * top), "|", color=_MARK,
                markersize=9, markeredgewidth=1.4)
    ax.axhline(0, color="#888888", linewidth=0.6)
    ax.set_xlim(xs[0], xs[-1])
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.25)


def plot_correspondence_curves(path: str | Path, results: Sequence[Any], *,
                               title: str | None = None) -> Path:
    """Kim et al. curves of correspondence quality, one line per strategy.

    Parameters
    ----------
    path : str or Path
    results : sequence of rmvm.evaluation.correspondence.CorrespondenceResult
        Each drawn as its mean curve (solid) and, where the mirrored ground truth exists,
        its symmetry-aware curve (dotted, same colour); the first result's random-map
        reference in grey when it was computed.
    title : str, optional
    """
    if not results:
        raise ValueError("no correspondence results to plot")
    fig = _new_figure((6.4, 4.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    colors = _palette([r.strategy for r in results])
    for res in results:
        color = colors[res.strategy]
        ax.plot(res.radii, res.mean_curve(), color=color, lw=1.8,
                label=f"{res.strategy}: AUC {res.auc():.3f} ({len(res.pairs)} pairs)")
        sym = res.mean_curve("symmetric")
        if np.isfinite(sym).any():
            ax.plot(res.radii, sym, color=color, lw=1.0, ls=":",
                    label=f"{res.strategy}, mirror partner counted: AUC "
                          f"{res.auc('symmetric'):.3f}")
    rand = results[0].mean_curve("random")
    if np.isfinite(rand).any():
        ax.plot(results[0].radii, rand, color="0.6", lw=1.0, label="random map")
    ax.set_xlabel("geodesic error r (unit-area target)")
    ax.set_ylabel("fraction of vertices with error ≤ r")
    ax.set_xlim(float(results[0].radii[0]), float(results[0].radii[-1]))
    ax.set_ylim(0.0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    if title:
        ax.set_title(title, fontsize=9)
    return _save(fig, path)
