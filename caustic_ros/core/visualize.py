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
