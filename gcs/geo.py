"""Flat-earth conversions between WGS84 degrees and map-frame metres (x east, y north)
about a mission's ``[map] geo_origin``: good to centimetres over a few kilometres, the
size of a mission map (the autopilots' own LOCAL_NED projection is no better)."""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_378_137.0
"""WGS84's equatorial radius."""


def geo_to_map_m(origin: tuple[float, float], lat_deg: float,
                 lon_deg: float) -> tuple[float, float]:
    """A geographic point as map metres (x = east, y = north) of ``origin`` (flat earth)."""
    north = math.radians(lat_deg - origin[0]) * EARTH_RADIUS_M
    east = (math.radians(lon_deg - origin[1]) * EARTH_RADIUS_M
            * math.cos(math.radians(origin[0])))
    return (east, north)


def map_to_geo(origin: tuple[float, float], x_m: float, y_m: float) -> tuple[float, float]:
    """Map metres (x east, y north) of ``origin`` as (lat_deg, lon_deg): the inverse of
    :func:`geo_to_map_m`."""
    lat = origin[0] + math.degrees(y_m / EARTH_RADIUS_M)
    lon = origin[1] + math.degrees(x_m / (EARTH_RADIUS_M * math.cos(math.radians(origin[0]))))
    return (lat, lon)
