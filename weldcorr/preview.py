"""A picture a person can judge at a glance: scene and model before and after the correction.

``render_preview`` draws, with matplotlib's Agg backend (no display needed), the scene points
with the model at its nominal pose and at the corrected pose, seen from the top and from the
side, plus the figures given as text lines. All points are in the base frame, metres.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Most points drawn per cloud (more is slower and no clearer).
MAX_SCENE_POINTS = 5000
MAX_MODEL_POINTS = 2500
#: Margin around the model's extent shown in each view (metres).
VIEW_MARGIN_M = 0.05
#: Scene points below this height (base z, metres) are drawn light: the table.
TABLE_BAND_M = 0.004


def _clean(points: np.ndarray | None, name: str, limit: int, seed: int) -> np.ndarray:
    if points is None:
        return np.empty((0, 3))
    arr = np.asarray(points, dtype=np.float64).reshape(-1, 3) if np.size(points) else \
        np.empty((0, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"render_preview: {name} must be (N, 3), got {np.shape(points)}")
    arr = arr[np.isfinite(arr).all(axis=1)]
    if len(arr) > limit:
        arr = arr[np.random.default_rng(seed).choice(len(arr), limit, replace=False)]
    return arr


def _side_axis(model: np.ndarray) -> np.ndarray:
    """Unit horizontal direction of the model's longest extent (the side view's abscissa)."""
    if len(model) < 3:
        return np.array([1.0, 0.0])
    xy = model[:, :2] - model[:, :2].mean(axis=0)
    _, vecs = np.linalg.eigh(xy.T @ xy)
    axis = vecs[:, -1]
    return axis if axis[0] >= 0 else -axis


def render_preview(scene_pts: np.ndarray, model_nominal_pts: np.ndarray,
                   model_corrected_pts: np.ndarray, lines: Sequence[str],
                   path: str | Path | None = None) -> bytes:
    """PNG bytes: top and side views of the scene with the model before and after correction.

    Points (N, 3) in the base frame, metres (NaN rows dropped, large clouds subsampled);
    ``lines`` are printed under the views. Written to ``path`` too when given.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nominal = _clean(model_nominal_pts, "model_nominal_pts", MAX_MODEL_POINTS, 1)
    corrected = _clean(model_corrected_pts, "model_corrected_pts", MAX_MODEL_POINTS, 2)
    scene = _clean(scene_pts, "scene_pts", 10**9, 0)
    ref = np.vstack([nominal, corrected]) if len(nominal) + len(corrected) else scene
    if len(ref):  # keep the scene near the model, then subsample
        near = np.all((scene >= ref.min(axis=0) - VIEW_MARGIN_M)
                      & (scene <= ref.max(axis=0) + VIEW_MARGIN_M), axis=1)
        scene = _clean(scene[near], "scene_pts", MAX_SCENE_POINTS, 0)
    axis = _side_axis(ref)

    def coords(pts: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
        if view == "top":
            return pts[:, 0] * 1e3, pts[:, 1] * 1e3
        return (pts[:, :2] @ axis) * 1e3, pts[:, 2] * 1e3

    fig = Figure(figsize=(11, 8.5), dpi=72)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, 2, height_ratios=[1.0, 0.7, 0.32], hspace=0.35, wspace=0.15)
    for row, view in enumerate(("top", "side")):
        lo = ref.min(axis=0) - VIEW_MARGIN_M if len(ref) else np.zeros(3)
        hi = ref.max(axis=0) + VIEW_MARGIN_M if len(ref) else np.ones(3)
        box = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
        bx, by = coords(box, view)
        for col, (model, colour, label) in enumerate(
                ((nominal, "tab:red", "before (nominal)"),
                 (corrected, "tab:green", "after (corrected)"))):
            ax = fig.add_subplot(grid[row, col])
            if len(model):
                mx, my = coords(model, view)
                ax.scatter(mx, my, s=2.0, c=colour, alpha=0.5, linewidths=0, label="model")
            if len(scene):
                sx, sy = coords(scene, view)
                low = scene[:, 2] < TABLE_BAND_M  # table-level points drawn light
                ax.scatter(sx[low], sy[low], s=0.5, c="0.75", linewidths=0)
                ax.scatter(sx[~low], sy[~low], s=0.7, c="k", linewidths=0, label="scene")
            ax.set_xlim(bx.min(), bx.max())
            ax.set_ylim(by.min(), by.max())
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(f"{view} view, {label}", fontsize=10)
            ax.set_xlabel("x [mm]" if view == "top" else "along part [mm]", fontsize=8)
            ax.set_ylabel("y [mm]" if view == "top" else "z [mm]", fontsize=8)
            ax.tick_params(labelsize=7)
            if row == 0:
                ax.legend(loc="upper right", fontsize=7, markerscale=4)
    text_ax = fig.add_subplot(grid[2, :])
    text_ax.axis("off")
    text_ax.text(0.0, 1.0, "\n".join(str(s) for s in lines), va="top", ha="left",
                 family="monospace", fontsize=9, transform=text_ax.transAxes)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    data = buf.getvalue()
    if path is not None:
        Path(path).write_bytes(data)
    return data
