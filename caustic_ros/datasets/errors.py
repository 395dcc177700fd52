"""Errors of the dataset readers."""

from caustic_ros.errors import CausticError


class DatasetError(CausticError):
    """A dataset folder that is missing, empty, or holds images without masks (or masks
    without images, or pairs of different sizes)."""
