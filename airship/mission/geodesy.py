"""The local NED frame about home and geodetic positions (flat earth).

Home is the geodetic origin of the simulation's NED frame: it places the vehicle on the map for
ground stations and gives mission items (latitude, longitude, altitude) their NED positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from airship.physics.constants import DEG, EARTH_RADIUS_M

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the local NED frame: latitude and longitude (deg), altitude (m MSL)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0

    def __post_init__(self):
        if not all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.alt_m)):
            raise ValueError("home must be finite")
        if not -89.0 <= self.lat_deg <= 89.0:
            raise ValueError(f"home latitude must be within +-89 deg, got {self.lat_deg}")


HOME_ORIGIN = Home()


def clip_int(x, lo: int, hi: int) -> int:
    """``x`` rounded towards the box [lo, hi], as an int."""
    return int(min(hi, max(lo, x)))


@njit(cache=True)
def round_within(x, lo, hi):
    """``x`` rounded (half to even, as Python's ``round``) into [lo, hi], compiled. The bounds
    are whole numbers, so clipping first gives what rounding then clipping would, without an
    integer overflow for a huge ``x``."""
    return round(min(hi, max(lo, x)))


@njit(cache=True)
def global_from_ned(north, east, down, lat0_deg, lon0_deg, alt0_m):
    """Compiled core of :func:`global_from_local`: (lat degE7, lon degE7, alt mm) as ints,
    the altitude clipped to int32."""
    lat = lat0_deg + north / EARTH_RADIUS_M / DEG
    lon = lon0_deg + east / (EARTH_RADIUS_M * math.cos(lat0_deg * DEG)) / DEG
    lat = min(90.0, max(-90.0, lat))
    lon = (lon + 180.0) % 360.0 - 180.0
    alt = round_within((alt0_m - down) * 1e3, float(INT32_MIN), float(INT32_MAX))
    return round(lat * 1e7), round(lon * 1e7), alt


def global_from_local(p_n, home: Home = HOME_ORIGIN) -> tuple[int, int, int]:
    """NED position (m) -> (lat degE7, lon degE7, alt mm), flat earth about ``home``.

    lat = lat0 + north / R, lon = lon0 + east / (R cos lat0), alt = alt0 - down, R the WGS-84
    semi-major axis. One degE7 of latitude is 1.1 cm: the round trip is within 0.6 cm.
    """
    north, east, down = (float(a) for a in p_n)
    lat, lon, alt = global_from_ned(north, east, down, home.lat_deg, home.lon_deg, home.alt_m)
    return int(lat), int(lon), int(alt)


def local_from_global(lat_e7: int, lon_e7: int, alt_mm: int, home: Home = HOME_ORIGIN
                      ) -> np.ndarray:
    """Inverse of :func:`global_from_local`: NED position (3,), m."""
    dlat = lat_e7 * 1e-7 - home.lat_deg
    dlon = (lon_e7 * 1e-7 - home.lon_deg + 180.0) % 360.0 - 180.0
    return np.array([dlat * DEG * EARTH_RADIUS_M,
                     dlon * DEG * EARTH_RADIUS_M * math.cos(home.lat_deg * DEG),
                     home.alt_m - alt_mm * 1e-3])
