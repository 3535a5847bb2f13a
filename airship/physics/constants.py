"""Physical constants, in SI units. Nothing else in the project writes these numbers."""

G0 = 9.80665
"""Standard gravity, m/s^2."""

DEG = 0.017453292519943295
"""One degree in radians."""

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, m: the flat-earth conversion of local NED to latitude/longitude."""
