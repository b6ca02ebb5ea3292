"""matplotlib plumbing of the figures: Agg figures without pyplot, saving, colours, ticks.

matplotlib is optional (``pip install 'rmvm[report]'``): it is imported through
:func:`rmvm._imports.import_optional` when a figure is made, never at import time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rmvm._imports import import_optional

_DPI = 120
_EXTRA = "report"


def _mpl() -> tuple[Any, Any]:
    """``(Figure, FigureCanvasAgg)``, or ImportError with the install hint."""
    figure = import_optional("matplotlib.figure", _EXTRA)
    agg = import_optional("matplotlib.backends.backend_agg", _EXTRA)
    return figure.Figure, agg.FigureCanvasAgg


def _new_figure(figsize: tuple[float, float], layout: str | None = None) -> Any:
    Figure, FigureCanvasAgg = _mpl()
    fig = Figure(figsize=figsize, dpi=_DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format="png", facecolor="white")
    return path


def _palette(methods: Sequence[str]) -> dict[str, Any]:
    colors = import_optional("matplotlib", _EXTRA).colormaps["tab10"].colors
    return {m: colors[i % len(colors)] for i, m in enumerate(methods)}


def _tick_labels(ax: Any, axis: str, labels: Sequence[str]) -> None:
    """Class labels on an axis, rotated when they would collide."""
    ticks = np.arange(len(labels))
    longest = max((len(s) for s in labels), default=0)
    if axis == "x":
        ax.set_xticks(ticks)
        if longest > 3 or len(labels) > 15:
            ax.set_xticklabels(labels, rotation=45 if longest > 3 else 90,
                               ha="right" if longest > 3 else "center",
                               rotation_mode="anchor" if longest > 3 else "default")
        else:
            ax.set_xticklabels(labels)
    else:
        ax.set_yticks(ticks)
        ax.set_yticklabels(labels)
