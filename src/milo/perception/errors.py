"""Typed perception failures: each says what was wrong and where it came from."""

from __future__ import annotations


class PerceptionInputError(ValueError):
    """A sensor input that cannot be used: wrong shape or dtype, NaN, empty, out of range."""


class TimestampError(PerceptionInputError):
    """A sensor stream whose timestamps went backwards."""


class MissingWeightsError(FileNotFoundError):
    """A model's weight file or folder is not available locally and downloads are not allowed."""


class BackendUnavailableError(ImportError):
    """A model backend's Python package is missing or cannot be imported (e.g. a broken torchvision)."""
