"""The correspondence figure: two shaded meshes coloured by a function and its transfer."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rmvm._imports import import_optional
from rmvm.evaluation.report._plotting import _EXTRA, _new_figure, _save
from rmvm.evaluation.report.records import CorrespondenceExample

__all__ = ["plot_correspondence"]


def _face_colors(values: np.ndarray, faces: np.ndarray, cmap: Any, norm: Any) -> np.ndarray:
    """RGBA per face from the mean of its vertex values (NaN vertices ignored; all-NaN grey)."""
    vals = np.asarray(values, dtype=np.float64)[faces]
    finite = np.isfinite(vals)
    cnt = finite.sum(axis=1)
    mean = np.divide(np.where(finite, vals, 0.0).sum(axis=1), cnt,
                     out=np.full(len(faces), np.nan), where=cnt > 0)
    rgba = cmap(norm(np.where(np.isfinite(mean), mean, 0.0)))
    rgba[~np.isfinite(mean)] = (0.75, 0.75, 0.75, 1.0)
    return rgba


def _view_direction(elev: float, azim: float) -> np.ndarray:
    """Unit vector from the scene towards the camera of an mplot3d view."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _screen_axes(elev: float, azim: float) -> np.ndarray:
    """Rows: the screen's right and up directions of an mplot3d view, shape (2, 3)."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([[-np.sin(a), np.cos(a), 0.0],
                     [-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)]])


def _to_plot_coords(vertices: np.ndarray, up: str) -> np.ndarray:
    """Rotate so that the mesh's ``up`` axis becomes mplot3d's z (a proper rotation)."""
    v = np.asarray(vertices, dtype=np.float64)
    if up == "z":
        return v
    if up == "y":  # (x, y, z) -> (x, -z, y): +90 degrees about x
        return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    if up == "x":  # (x, y, z) -> (y, z, x): cyclic
        return np.column_stack([v[:, 1], v[:, 2], v[:, 0]])
    raise ValueError(f"up must be 'x', 'y' or 'z', got {up!r}")


def _colour_limits(va: np.ndarray, vb: np.ndarray) -> tuple[float, float, bool]:
    """Colour limits shared by both meshes (1st-99th percentile) and whether they are
    symmetric about 0 (values of both signs)."""
    both = np.concatenate([va[np.isfinite(va)], vb[np.isfinite(vb)]])
    if both.size == 0:
        lo, hi = -1.0, 1.0
    else:
        lo, hi = float(np.percentile(both, 1)), float(np.percentile(both, 99))
    signed = lo < 0 < hi
    if signed:
        m = max(-lo, hi)
        lo, hi = -m, m
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return lo, hi, signed


def _shaded_colors(tri: np.ndarray, rgba: np.ndarray, light: np.ndarray) -> np.ndarray:
    """``rgba`` (n_faces, 4) darkened by two-sided Lambertian shading of ``tri`` (n, 3, 3)."""
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    shade = 0.45 + 0.55 * np.abs(normals @ light)
    rgba[:, :3] *= shade[:, None]
    return rgba


def _frame(ax: Any, p: np.ndarray, screen: np.ndarray, elev: float, azim: float) -> None:
    """Orthographic view of the points ``p`` (n, 3), equal aspect, filling the panel."""
    mins, maxs = p.min(axis=0), p.max(axis=0)
    centre = (mins + maxs) / 2
    extent = np.maximum(maxs - mins, 1e-9 * float(np.max(maxs - mins)))
    ax.set_xlim(centre[0] - extent[0] / 2, centre[0] + extent[0] / 2)
    ax.set_ylim(centre[1] - extent[1] / 2, centre[1] + extent[1] / 2)
    ax.set_zlim(centre[2] - extent[2] / 2, centre[2] + extent[2] / 2)
    # equal aspect (box proportional to the data) and a zoom that makes the projected
    # mesh fill ~92% of the square panel: mplot3d scales the box to norm 1 ~ the panel
    onscreen = 2.0 * np.abs((p - centre) @ screen.T).max()
    ax.set_box_aspect(extent, zoom=0.92 * float(np.linalg.norm(extent)) / onscreen)
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def plot_correspondence(
    path: str | Path,
    example: CorrespondenceExample,
    *,
    up: str = "y",
    elev: float = 10.0,
    azim: float = -90.0,
    cmap: str | None = None,
) -> Path:
    """Two meshes side by side, coloured with one colormap and the same colour limits.

    Faces are coloured by the mean of their vertex values, with a simple two-sided
    Lambertian shading (computed per face, vectorised) so that the surface reads as 3D.
    Orthographic projection, equal aspect, axes off.

    Parameters
    ----------
    path : str or Path
    example : CorrespondenceExample
    up : {"y", "z", "x"}
        The meshes' up axis (FAUST, SHREC: ``"y"``).
    elev, azim : float
        mplot3d view angles after the ``up`` axis is turned to z; the defaults look at the
        ``+z`` side of a y-up mesh (the front of a FAUST body).
    cmap : str, optional
        Default ``"coolwarm"`` with limits symmetric about 0 when the values change sign
        (eigenvectors), otherwise ``"viridis"`` over their range.

    Returns
    -------
    Path
    """
    mpl = import_optional("matplotlib", _EXTRA)
    art3d = import_optional("mpl_toolkits.mplot3d.art3d", _EXTRA)
    import_optional("mpl_toolkits.mplot3d", _EXTRA)  # registers the "3d" projection
    colors_mod = import_optional("matplotlib.colors", _EXTRA)
    cm_mod = import_optional("matplotlib.cm", _EXTRA)

    va, vb = np.asarray(example.values_a, float), np.asarray(example.values_b, float)
    lo, hi, signed = _colour_limits(va, vb)
    cmap_obj = mpl.colormaps[cmap or ("coolwarm" if signed else "viridis")]
    norm = colors_mod.Normalize(vmin=lo, vmax=hi, clip=True)
    light = _view_direction(elev, azim)
    light = light + np.array([0.0, 0.0, 0.35])  # a little from above
    light /= np.linalg.norm(light)

    side, top_in, bottom_in = 4.2, 0.55, 0.95  # inches: square panels, title, captions
    fig = _new_figure((2 * side, side + top_in + bottom_in))
    height = fig.get_figheight()
    screen = _screen_axes(elev, azim)
    panels = [
        (example.vertices_a, example.faces_a, va, example.label_a),
        (example.vertices_b, example.faces_b, vb, example.label_b),
    ]
    for k, (verts, faces, vals, label) in enumerate(panels):
        if len(vals) != len(verts):
            raise ValueError(f"{label}: {len(vals)} values for {len(verts)} vertices")
        ax = fig.add_axes((0.5 * k, bottom_in / height, 0.5, side / height), projection="3d")
        p = _to_plot_coords(verts, up)
        f = np.asarray(faces, dtype=np.int64)
        tri = p[f]
        rgba = _shaded_colors(tri, _face_colors(vals, f, cmap_obj, norm), light)
        # edges in the face colour hide the hairline seams Agg leaves between polygons
        coll = art3d.Poly3DCollection(tri, facecolors=rgba, edgecolors=rgba,
                                      linewidths=0.15)
        ax.add_collection3d(coll)
        _frame(ax, p, screen, elev, azim)
        fig.text(0.25 + 0.5 * k, (bottom_in - 0.08) / height, label, ha="center", va="top",
                 fontsize=10)
    cax = fig.add_axes((0.3, 0.22 / height, 0.4, 0.16 / height))
    sm = cm_mod.ScalarMappable(norm=norm, cmap=cmap_obj)
    cb = fig.colorbar(sm, cax=cax, orientation="horizontal")
    cb.ax.tick_params(labelsize=8)
    fig.suptitle(example.title, fontsize=12, y=1 - 0.12 / height, va="top")
    return _save(fig, path)
