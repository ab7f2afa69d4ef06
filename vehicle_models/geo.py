"""WGS84 <-> the fleet's local ENU frame (x east, y north, metres; up = height above the origin).

Horizontal coordinates use PROJ's azimuthal equidistant projection centred on
the origin (through pyproj): distances and bearings from the origin are exact,
and over a 20 km map the frame agrees with the topocentric tangent plane to
millimetres while keeping "up" the local vertical, so a vehicle's altitude is
simply its height above the origin's ellipsoidal height.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pyproj import Transformer

__all__ = ["LocalFrame"]


@dataclass(frozen=True)
class LocalFrame:
    lat0: float
    lon0: float
    alt0: float = 0.0
    _proj: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        crs = f"+proj=aeqd +lat_0={self.lat0} +lon_0={self.lon0} +ellps=WGS84 +units=m"
        object.__setattr__(self, "_proj", Transformer.from_crs("EPSG:4326", crs, always_xy=True))

    def to_local(
        self, lat: float, lon: float, alt: float | None = None
    ) -> tuple[float, float, float]:
        """(lat, lon, alt) in degrees/metres -> (x east, y north, z up) in metres."""
        x, y = self._proj.transform(lon, lat)
        z = 0.0 if alt is None else alt - self.alt0
        return (float(x), float(y), z)

    def to_geodetic(self, x: float, y: float, z: float = 0.0) -> tuple[float, float, float]:
        """(x, y, z) local metres -> (lat, lon, alt)."""
        lon, lat = self._proj.transform(x, y, direction="INVERSE")
        return (float(lat), float(lon), self.alt0 + z)
