"""A picture a person can judge at a glance: scene and model before and after the correction.

``render_preview`` draws, with matplotlib's Agg backend (no display needed), the scene points
with the model at its nominal pose and at the corrected pose, seen from the top and from the
side, plus the figures given as text lines. All points are in the base frame, metres.
The points are rasterized with numpy into one canvas (matplotlib only draws that image and
the text), so the cost hardly depends on the number of points.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Most points drawn per cloud (beyond this the picture does not get clearer).
MAX_SCENE_POINTS = 40000
MAX_MODEL_POINTS = 10000
#: Margin around the model's extent shown in each view (metres).
VIEW_MARGIN_M = 0.05
#: Scene points below this height (base z, or above the nominal part's bottom along a table
#: normal given as ``up``; metres) are drawn light: the table.
TABLE_BAND_M = 0.004

#: A table normal closer to base z than one degree is drawn as base z (a measured support plane
#: is never exactly level).
LEVEL_COS = float(np.cos(np.radians(1.0)))

_SCENE_RGB = np.array([0.1, 0.1, 0.1])
_TABLE_RGB = np.array([0.8, 0.8, 0.8])
_BEFORE_RGB = np.array([0.84, 0.15, 0.16])   # red: model at the nominal pose
_AFTER_RGB = np.array([0.17, 0.63, 0.17])    # green: model at the corrected pose


def _clean(points: np.ndarray | None, name: str, limit: int, seed: int) -> np.ndarray:
    if points is None or np.size(points) == 0:
        return np.empty((0, 3))
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"render_preview: {name} must be (N, 3), got {arr.shape}")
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


def _paint(img: np.ndarray, extent: tuple[float, float, float, float], x: np.ndarray,
           y: np.ndarray, rgb: np.ndarray, alpha: float, dot: int) -> None:
    """Blend points (x, y in the panel's units) into ``img`` as dot x dot pixel squares."""
    H, W, _ = img.shape
    x0, x1, y0, y1 = extent
    col = np.floor((x - x0) / (x1 - x0) * W).astype(np.int64)
    row = np.floor((y1 - y) / (y1 - y0) * H).astype(np.int64)
    for dr in range(dot):
        for dc in range(dot):
            r, c = row + dr, col + dc
            ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            idx = np.unique(r[ok] * W + c[ok])
            flat = img.reshape(-1, 3)
            flat[idx] = flat[idx] * (1.0 - alpha) + rgb * alpha


# Layout in pixels (figure 800 x 620 at 72 dpi): two columns of panels, top row the top view,
# second row the side view, text below. The points are painted into one numpy canvas shown
# with ``figimage`` (no resampling, no axes), so matplotlib only draws one image and text.
_FIG_PX = (800, 620)
_COLS_X = (10, 405)
_PANEL_W = 385
_ROWS = ((28, 250), (318, 190))  # (top y, height) of each row's panel slot
_TEXT_Y = 525


def _scale_bar_mm(px_per_mm: float, panel_w: int) -> float:
    for length in (500.0, 200.0, 100.0, 50.0, 20.0, 10.0, 5.0):
        if length * px_per_mm <= 0.3 * panel_w:
            return length
    return 5.0


def render_preview(scene_pts: np.ndarray, model_nominal_pts: np.ndarray,
                   model_corrected_pts: np.ndarray, lines: Sequence[str],
                   path: str | Path | None = None, up=None) -> bytes:
    """PNG bytes: top and side views of the scene with the model before and after correction.

    Points (N, 3) in the base frame, metres (NaN rows dropped, large clouds subsampled);
    ``lines`` are printed under the views. Written to ``path`` too when given. ``up`` (base
    frame; default base z) is the table's normal: the top view looks down it, and for a direction
    more than a degree from z the views are of the base frame turned so that it becomes z.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from weldcorr.registration.geometry import rotation_onto_z

    nominal = _clean(model_nominal_pts, "model_nominal_pts", MAX_MODEL_POINTS, 1)
    corrected = _clean(model_corrected_pts, "model_corrected_pts", MAX_MODEL_POINTS, 2)
    scene = _clean(scene_pts, "scene_pts", 10**9, 0)
    R = np.eye(3) if up is None else rotation_onto_z(up)
    turned = float(R[2, 2]) < LEVEL_COS  # a table within a degree of level is drawn as level
    table_z = 0.0  # the table's height in the drawn frame: base z = 0, or under the nominal part
    if turned:
        nominal, corrected, scene = nominal @ R.T, corrected @ R.T, scene @ R.T
        table_z = float(nominal[:, 2].min()) if len(nominal) else 0.0
    ref = np.vstack([nominal, corrected]) if len(nominal) + len(corrected) else scene
    if len(ref):
        lo, hi = ref.min(axis=0) - VIEW_MARGIN_M, ref.max(axis=0) + VIEW_MARGIN_M
    else:
        lo, hi = np.zeros(3), np.full(3, 0.1)
    if len(scene):  # keep the scene near the model, then subsample
        scene = _clean(scene[np.all((scene >= lo) & (scene <= hi), axis=1)], "scene_pts",
                       MAX_SCENE_POINTS, 0)
    axis = _side_axis(ref)

    def coords(pts: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray]:
        if view == "top":
            return pts[:, 0] * 1e3, pts[:, 1] * 1e3
        return (pts[:, :2] @ axis) * 1e3, pts[:, 2] * 1e3

    W, H = _FIG_PX
    canvas = np.ones((H, W, 3))
    fig = Figure(figsize=(W / 72, H / 72), dpi=72)
    FigureCanvasAgg(fig)

    def label(x_px: float, y_px: float, text: str, **kw) -> None:
        kw.setdefault("fontsize", 9)
        fig.text(x_px / W, 1.0 - y_px / H, text, va="top", ha="left", **kw)

    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
    low = scene[:, 2] < table_z + TABLE_BAND_M
    for (top, slot_h), view in zip(_ROWS, ("top", "side"), strict=True):
        bx, by = coords(corners, view)
        extent = (bx.min(), bx.max(), by.min(), by.max())
        px_per_mm = min(_PANEL_W / (extent[1] - extent[0]), slot_h / (extent[3] - extent[2]))
        ph = max(int((extent[3] - extent[2]) * px_per_mm), 1)
        pw = max(int((extent[1] - extent[0]) * px_per_mm), 1)
        sx, sy = coords(scene, view)
        if turned:  # the base frame's axes are not the views' axes
            names = ("table x", "table y") if view == "top" else ("along part", "height")
        else:
            names = ("x", "y") if view == "top" else ("along part", "z")
        for x0, (model, rgb, what) in zip(_COLS_X, (
                (nominal, _BEFORE_RGB, "before: model at nominal (red)"),
                (corrected, _AFTER_RGB, "after: model corrected (green)")), strict=True):
            img = np.ones((ph, pw, 3))
            _paint(img, extent, sx[low], sy[low], _TABLE_RGB, 1.0, 1)
            _paint(img, extent, sx[~low], sy[~low], _SCENE_RGB, 1.0, 2)
            mx, my = coords(model, view)
            _paint(img, extent, mx, my, rgb, 0.5, 2)
            img[[0, -1], :] = 0.5  # frame
            img[:, [0, -1]] = 0.5
            bar_mm = _scale_bar_mm(px_per_mm, pw)
            bar_px = max(int(bar_mm * px_per_mm), 2)
            img[ph - 8:ph - 5, 6:6 + bar_px] = 0.0
            canvas[top:top + ph, x0:x0 + pw] = img
            label(x0, top - 18, f"{view} view, {what}", fontsize=10)
            label(x0 + 8, top + ph - 24, f"{bar_mm:g} mm", fontsize=8)
            label(x0, top + ph + 2,
                  f"{names[0]} {extent[0]:.0f}..{extent[1]:.0f} mm, "
                  f"{names[1]} {extent[2]:.0f}..{extent[3]:.0f} mm", fontsize=8, color="0.3")
    fig.figimage((canvas * 255).astype(np.uint8), xo=0, yo=0, origin="upper")
    legend = "scene: dark grey (light grey: table level)"
    label(10, _TEXT_Y, "\n".join([legend, *(str(s) for s in lines)]), family="monospace")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72, pil_kwargs={"compress_level": 2})  # fast encode
    data = buf.getvalue()
    if path is not None:
        Path(path).write_bytes(data)
    return data
