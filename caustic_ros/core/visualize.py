"""Pictures for people: mask overlays and contact sheets (PNG-ready BGR arrays)."""

from __future__ import annotations

import cv2
import numpy as np

from caustic_ros.core.image_format import to_bgr8

#: Overlay colour for caustic pixels (BGR magenta: rare on the seabed, visible on blue water).
OVERLAY_BGR = (255, 0, 255)


def overlay_mask(image: np.ndarray, mask: np.ndarray, *, alpha: float = 0.45) -> np.ndarray:
    """Tint caustic pixels of ``image`` and outline the mask's contours.

    Args:
        image: ``(H, W[, C])`` camera image (see :func:`to_bgr8`).
        mask: ``(H, W) uint8``, non-zero = caustic.

    Returns:
        ``(H, W, 3) uint8`` BGR.
    """
    bgr = to_bgr8(image).copy()
    caustic = mask > 0
    tint = np.empty_like(bgr)
    tint[:] = OVERLAY_BGR
    bgr[caustic] = cv2.addWeighted(bgr, 1.0 - alpha, tint, alpha, 0.0)[caustic]
    contours, _ = cv2.findContours(caustic.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(bgr, contours, -1, OVERLAY_BGR, 1)
    return bgr


def contact_sheet(rows: list[list[np.ndarray]], *, titles: list[str] | None = None,
                  tile_width: int = 320, gap: int = 4) -> np.ndarray:
    """Lay out rows of images as one picture, every tile scaled to ``tile_width``.

    Args:
        rows: each row a list of ``(H, W[, C])`` images; rows may have different lengths.
        titles: optional column titles drawn above the first row.

    Returns:
        ``(H, W, 3) uint8`` BGR.
    """
    tiles = []
    for row in rows:
        scaled = []
        for image in row:
            bgr = to_bgr8(image)
            scale = tile_width / bgr.shape[1]
            scaled.append(cv2.resize(bgr, (tile_width, max(1, round(bgr.shape[0] * scale))),
                                     interpolation=cv2.INTER_AREA))
        tiles.append(scaled)
    columns = max(len(row) for row in tiles)
    tile_height = max(t.shape[0] for row in tiles for t in row)
    header = 24 if titles else 0
    sheet = np.full((header + len(tiles) * (tile_height + gap) + gap, columns * (tile_width + gap) + gap, 3),
                    255, np.uint8)
    for c, title in enumerate(titles or []):
        cv2.putText(sheet, title, (gap + c * (tile_width + gap) + 4, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (20, 20, 20), 1, cv2.LINE_AA)
    for r, row in enumerate(tiles):
        for c, tile in enumerate(row):
            y = header + gap + r * (tile_height + gap)
            x = gap + c * (tile_width + gap)
            sheet[y:y + tile.shape[0], x:x + tile_width] = tile
    return sheet


#: Colours of drawn features (BGR): kept ones green, the right camera's matches cyan.
FEATURE_BGR = (60, 220, 60)
STEREO_BGR = (255, 220, 0)


def draw_features(image: np.ndarray, points: np.ndarray, *, matched: np.ndarray | None = None,
                  radius: int = 3) -> np.ndarray:
    """Mark feature points on a copy of ``image``.

    Args:
        image: ``(H, W[, C])`` camera image.
        points: ``(N, 2)`` pixel coordinates.
        matched: ``(N,) bool`` features that found a stereo match (drawn filled), or None.

    Returns:
        ``(H, W, 3) uint8`` BGR.
    """
    bgr = to_bgr8(image).copy()
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    for index, (u, v) in enumerate(points):
        filled = matched is not None and bool(matched[index])
        cv2.circle(bgr, (int(round(u)), int(round(v))), radius, STEREO_BGR if filled else FEATURE_BGR,
                   -1 if filled else 1, cv2.LINE_AA)
    return bgr


def trajectory_plot(paths: dict[str, np.ndarray], *, size: tuple[int, int] = (640, 480),
                    colours: dict[str, tuple[int, int, int]] | None = None, title: str = "") -> np.ndarray:
    """A top view of trajectories: x against y with equal scales, a metre grid and a legend.

    Args:
        paths: name -> ``(N, 2)`` positions in metres (e.g. the x and y of the poses); the
            first is drawn widest (the reference), later ones on top of it.
        size: ``(width, height)`` of the picture.
        colours: name -> BGR; default a palette.
        title: drawn at the top.

    Returns:
        ``(H, W, 3) uint8`` BGR.
    """
    width, height = size
    palette = [(40, 40, 220), (200, 120, 0), (0, 160, 0), (160, 0, 160)]
    colours = colours or {name: palette[i % len(palette)] for i, name in enumerate(paths)}
    plot = np.full((height, width, 3), 255, np.uint8)
    margin = 48
    points = np.vstack([np.asarray(p, np.float64).reshape(-1, 2) for p in paths.values() if len(p)]) \
        if any(len(p) for p in paths.values()) else np.zeros((1, 2))
    low, high = points.min(axis=0), points.max(axis=0)
    span = max(float((high - low).max()), 0.1) * 1.1
    centre = (low + high) / 2.0
    scale = min(width - 2 * margin, height - 2 * margin) / span

    def pixel(xy: np.ndarray) -> np.ndarray:
        # y up in the plot, as on a chart
        return np.column_stack([width / 2 + (xy[:, 0] - centre[0]) * scale,
                                height / 2 - (xy[:, 1] - centre[1]) * scale]).round().astype(np.int32)

    step = 10.0 ** np.floor(np.log10(span / 2)) if span > 0 else 1.0
    for axis in (0, 1):
        start = np.floor((centre[axis] - span) / step) * step
        for value in np.arange(start, centre[axis] + span, step):
            if axis == 0:
                x = int(round(width / 2 + (value - centre[0]) * scale))
                cv2.line(plot, (x, 0), (x, height), (235, 235, 235), 1)
            else:
                y = int(round(height / 2 - (value - centre[1]) * scale))
                cv2.line(plot, (0, y), (width, y), (235, 235, 235), 1)
    for order, (name, path) in enumerate(paths.items()):
        path = np.asarray(path, np.float64).reshape(-1, 2)
        if len(path) > 1:
            # Later paths thinner, so that one lying on an earlier one still shows both.
            cv2.polylines(plot, [pixel(path)], False, colours[name], max(1, 5 - 2 * order), cv2.LINE_AA)
        if len(path):
            cv2.circle(plot, tuple(int(v) for v in pixel(path[:1])[0]), 5, colours[name], -1, cv2.LINE_AA)
    for index, name in enumerate(paths):
        y = 44 + 20 * index
        cv2.line(plot, (12, y - 5), (36, y - 5), colours[name], 3)
        cv2.putText(plot, name, (44, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    cv2.putText(plot, f"{title}  (grid {step:g} m, dot = start)".strip(), (12, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (20, 20, 20), 1, cv2.LINE_AA)
    return plot


def disparity_image(disparity: np.ndarray) -> np.ndarray:
    """``(H, W, 3) uint8`` colour-mapped disparities for viewing (turbo, low to high); unknown ones black.

    The colours span the 2nd to 98th percentile, so that a few wild values at the canvas
    border do not flatten the seabed's relief into one colour.
    """
    known = np.isfinite(disparity)
    view = np.zeros((*disparity.shape, 3), np.uint8)
    if not known.any():
        return view
    low, high = (float(v) for v in np.percentile(disparity[known], [2.0, 98.0]))
    scaled = np.zeros(disparity.shape, np.uint8)
    share = np.clip((disparity[known] - low) / max(high - low, 1e-6), 0.0, 1.0)
    scaled[known] = np.rint(255.0 * share).astype(np.uint8)
    colours = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    view[known] = colours[known]
    return view


def disparity_view(disparity: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """A disparity map as a tile of an image's ``shape``: colour-mapped, turned upright, scaled.

    A pair whose baseline runs along the image's columns is rectified onto a canvas turned a
    quarter: it is turned back so that it lies like its image. A pair placed by one
    homography has no disparity; its tile says so.
    """
    height, width = int(shape[0]), int(shape[1])
    if disparity is None:
        tile = np.full((height, width, 3), 96, np.uint8)
        cv2.putText(tile, "homography: no disparity", (8, height // 2), cv2.FONT_HERSHEY_SIMPLEX,
                    max(0.4, width / 900), (235, 235, 235), 1, cv2.LINE_AA)
        return tile
    view = disparity_image(disparity)
    if (view.shape[0] > view.shape[1]) != (height > width):
        view = cv2.rotate(view, cv2.ROTATE_90_CLOCKWISE)
    return cv2.resize(view, (width, height), interpolation=cv2.INTER_NEAREST)


def gain_image(gain: np.ndarray, *, span: float = 4.0) -> np.ndarray:
    """``(H, W, 3) uint8`` BGR picture of a caustic gain field: calm light (1.0) mid-grey, more
    light towards white-yellow, less towards blue, saturating at ``span`` and ``1 / span``
    (log scale, so that halving and doubling look alike)."""
    level = np.clip(np.log(np.maximum(np.asarray(gain, np.float32), 1e-6)) / np.float32(np.log(span)), -1.0, 1.0)
    grey = ((level * 0.5 + 0.5) * 255.0 + 0.5).astype(np.uint8)
    return cv2.applyColorMap(grey, cv2.COLORMAP_CIVIDIS)
