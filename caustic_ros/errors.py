"""One error hierarchy for the whole package.

Library code raises these; nodes log them and skip the frame; the CLI prints the
message on one line and exits non-zero.
"""


class CausticError(Exception):
    """Base class of every error the package raises on bad input or configuration."""


class ImageEncodingError(CausticError):
    """An image message or array that cannot be decoded or encoded."""


class ModelError(CausticError):
    """A segmentation model that is missing, malformed or breaks the I/O contract."""


class BagError(CausticError):
    """A bag that cannot be read or written."""


class GeometryError(CausticError):
    """Camera models, poses or correspondences that make no geometric sense."""


class ConfigError(CausticError):
    """A parameter or parameter file with an invalid value."""
