"""Image files read and written with errors of the package's own, for the file commands.

Bytes are read and encoded here and decoded or written from memory, so that a missing,
undecodable or unwritable file is one :class:`~caustic_ros.errors.ImageEncodingError`
line rather than OpenCV's own warning on stderr as well.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from caustic_ros.errors import ImageEncodingError


def read_image(path: Path) -> np.ndarray:
    """The image in ``path`` as OpenCV's ``IMREAD_UNCHANGED`` gives it (bit depth and channels kept).

    The bytes are read here and decoded from memory so that a missing or undecodable
    file is one error of ours, not OpenCV's own warning on stderr as well.

    Raises:
        ImageEncodingError: the file cannot be read or is not an image OpenCV can decode.
    """
    import cv2

    try:
        data = path.read_bytes()
    except OSError as exc:
        reason = {FileNotFoundError: "no such file", IsADirectoryError: "a directory, not a file",
                  PermissionError: "permission denied"}.get(type(exc), exc.strerror or str(exc))
        msg = f"cannot read image {path}: {reason}"
        raise ImageEncodingError(msg) from None
    image = None
    if data and not _png_without_header(data):  # cv2.imdecode raises on an empty buffer instead of returning None
        # A malformed PNG makes OpenCV's decoder print lines of its own; the error below says it.
        level = cv2.getLogLevel() if hasattr(cv2, "getLogLevel") else None
        if level is not None:
            cv2.setLogLevel(0)
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error:
            image = None
        finally:
            if level is not None:
                cv2.setLogLevel(level)
    if image is None:
        msg = f"cannot read image {path}: not an image OpenCV can decode"
        raise ImageEncodingError(msg)
    return image


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_HEADER_CHUNK = b"\x00\x00\x00\x0dIHDR"  # every PNG's first chunk: 13 bytes of IHDR


def _png_without_header(data: bytes) -> bool:
    """A PNG signature not followed by its header chunk: libpng would say so on stderr itself,
    past any log level of OpenCV's (OpenCV 4.6 leaves libpng's error handler in place)."""
    return data.startswith(_PNG_SIGNATURE) and data[8:16] != _PNG_HEADER_CHUNK


def write_png(path: Path, image: np.ndarray) -> None:
    """Encode ``image`` as PNG and write it (encoded here, so a failure is our one line, not OpenCV's warning).

    Raises:
        ImageEncodingError: the image cannot be encoded or the file cannot be written.
    """
    _write(path, image, ".png")


def write_tiff(path: Path, image: np.ndarray) -> None:
    """Encode ``image`` as TIFF (float32 planes stay float32) and write it, as :func:`write_png` does.

    Raises:
        ImageEncodingError: the image cannot be encoded or the file cannot be written.
    """
    _write(path, image, ".tiff")


def _write(path: Path, image: np.ndarray, extension: str) -> None:
    import cv2

    try:
        ok, encoded = cv2.imencode(extension, image)
    except cv2.error:
        ok = False
    if not ok:
        msg = f"cannot encode {path} as {extension[1:].upper()}"
        raise ImageEncodingError(msg)
    try:
        path.write_bytes(encoded.tobytes())
    except OSError as exc:
        msg = f"cannot write {path}: {exc.strerror or exc}"
        raise ImageEncodingError(msg) from None
