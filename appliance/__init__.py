"""Contactless 3D fingerprint capture appliance."""

__version__ = "0.1.0"
