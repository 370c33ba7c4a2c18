"""Coordinates: lng/lat/alt <-> local metres, polygons in local metres."""

from aatc.geo.frame import LocalFrame

__all__ = ["LocalFrame"]
