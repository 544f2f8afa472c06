"""Milo: an open-source robotic guide dog stack."""

__version__ = "0.1.0"
