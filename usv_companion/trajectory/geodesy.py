"""Local NED <-> WGS84 latitude/longitude around an origin (SPEC sections 1 and 9).

Method: a flat-earth (local tangent plane) approximation. The origin's WGS84 meridional
radius of curvature ``R_M`` and prime-vertical radius ``R_N`` scale latitude and longitude
offsets into metres::

    north = (lat - lat0) * R_M
    east  = wrap180(lon - lon0) * R_N * cos(lat0)

Both directions use exactly these two linear maps, so a round trip is exact to rounding
(well under a millimetre). Against a true ellipsoidal solution the error grows
quadratically with distance; its main term is the convergence of meridians,
``~ east * north * tan(lat0) / R``: about 0.6 m at 2 km north and 2 km east of a 45 deg
origin, ~1 cm within 250 m. Keep missions within a few kilometres of the origin.
Altitude is not handled (a boat sits at the surface). Works on Python floats and,
element-wise, on numpy arrays.
"""

from __future__ import annotations

import math
from typing import Any

WGS84_A_M = 6378137.0
"""WGS84 semi-major axis, metres."""
WGS84_F = 1.0 / 298.257223563
"""WGS84 flattening."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""WGS84 first eccentricity squared."""

MAX_ORIGIN_LAT_DEG = 89.9
"""The plane's east scale ``cos(lat0)`` degenerates at the poles; refuse origins beyond."""
_HALF_TURN_DEG = 180.0
_FULL_TURN_DEG = 360.0

Origin = tuple[float, float]
"""(latitude, longitude) of the local NED origin, degrees."""


def _check_origin(origin: Origin) -> tuple[float, float]:
    lat0, lon0 = float(origin[0]), float(origin[1])
    if not (math.isfinite(lat0) and math.isfinite(lon0)):
        raise ValueError(f"origin must be finite, got ({lat0}, {lon0})")
    if abs(lat0) > MAX_ORIGIN_LAT_DEG:
        raise ValueError(f"origin latitude {lat0} deg is beyond +-{MAX_ORIGIN_LAT_DEG} deg")
    if abs(lon0) > _HALF_TURN_DEG:
        raise ValueError(f"origin longitude {lon0} deg is outside [-180, 180]")
    return lat0, lon0


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """WGS84 (meridional R_M, prime-vertical R_N) radii of curvature at a latitude, metres."""
    s = math.sin(math.radians(lat_deg))
    w2 = 1.0 - WGS84_E2 * s * s
    r_n = WGS84_A_M / math.sqrt(w2)
    r_m = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * math.sqrt(w2))
    return r_m, r_n


def _scales(origin: Origin) -> tuple[float, float, float, float]:
    """(lat0, lon0, metres per degree north, metres per degree east) at the origin."""
    lat0, lon0 = _check_origin(origin)
    r_m, r_n = radii_of_curvature(lat0)
    deg = math.pi / _HALF_TURN_DEG
    return lat0, lon0, r_m * deg, r_n * math.cos(lat0 * deg) * deg


def _wrap180(deg: Any) -> Any:
    """Wrap an angle (float or array) in degrees to [-180, 180)."""
    return (deg + _HALF_TURN_DEG) % _FULL_TURN_DEG - _HALF_TURN_DEG


def geodetic_to_ned(lat: Any, lon: Any, origin: Origin) -> tuple[Any, Any]:
    """Latitude/longitude (degrees) to local (north, east) metres around `origin`."""
    lat0, lon0, m_per_deg_n, m_per_deg_e = _scales(origin)
    return (lat - lat0) * m_per_deg_n, _wrap180(lon - lon0) * m_per_deg_e


def ned_to_geodetic(north: Any, east: Any, origin: Origin) -> tuple[Any, Any]:
    """Local (north, east) metres around `origin` to latitude/longitude (degrees)."""
    lat0, lon0, m_per_deg_n, m_per_deg_e = _scales(origin)
    return lat0 + north / m_per_deg_n, _wrap180(lon0 + east / m_per_deg_e)
