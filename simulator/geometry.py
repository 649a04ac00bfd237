"""Bearing geometry (SI) and the catalogue of named bearings.

The catalogue is `catalogue.csv` beside this module, one row per bearing with the source of its numbers.
Lookup tolerates the usual spellings of a designation: manufacturer prefixes, seal/shield and clearance
suffixes (``SKF 6205-2RS JEM`` and ``6205-2Z/C3`` both find ``6205``).
"""
from __future__ import annotations

import csv
import difflib
import math
import re
from functools import lru_cache
from importlib import resources

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from simulator.errors import InputError, UnknownBearingError


class BearingGeometry(BaseModel):
    """Kinematic geometry of a rolling-element bearing, SI units.

    Attributes
    ----------
    name : str
        Catalogue name, or ``"custom"``.
    balls : int
        Number of rolling elements ``Nb``.
    ball_diameter : float
        Ball diameter ``d`` in m.
    pitch_diameter : float
        Pitch (cage) diameter ``D`` in m.
    contact_angle : float
        Contact angle ``alpha`` in rad (0 for a radially loaded deep-groove bearing).
    source : str
        Where the numbers come from.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "custom"
    balls: int = Field(ge=3, le=200)
    ball_diameter: float = Field(gt=0.0, lt=1.0)
    pitch_diameter: float = Field(gt=0.0, lt=10.0)
    contact_angle: float = Field(default=0.0, ge=0.0, lt=math.pi / 2)
    source: str = ""

    @model_validator(mode="after")
    def _balls_fit(self) -> "BearingGeometry":
        if self.ball_diameter >= self.pitch_diameter:
            raise ValueError("ball diameter must be smaller than the pitch diameter")
        # Nb balls of diameter d must fit on the pitch circle without overlapping.
        if self.balls * self.ball_diameter > math.pi * self.pitch_diameter:
            raise ValueError(
                f"{self.balls} balls of {self.ball_diameter * 1e3:g} mm do not fit on a "
                f"{self.pitch_diameter * 1e3:g} mm pitch circle"
            )
        return self

    @property
    def diameter_ratio(self) -> float:
        """``r = (d/D)·cos(alpha)``, the ratio every defect frequency depends on."""
        return self.ball_diameter / self.pitch_diameter * math.cos(self.contact_angle)

    @property
    def inner_race_diameter(self) -> float:
        """Inner-race contact diameter ``Di = D − d·cos(alpha)`` in m."""
        return self.pitch_diameter - self.ball_diameter * math.cos(self.contact_angle)

    @property
    def outer_race_diameter(self) -> float:
        """Outer-race contact diameter ``Do = D + d·cos(alpha)`` in m."""
        return self.pitch_diameter + self.ball_diameter * math.cos(self.contact_angle)

    def describe(self) -> str:
        """One line for people: ``6205: 9 balls, d 7.94 mm, D 39.04 mm, alpha 0 deg``."""
        return (
            f"{self.name}: {self.balls} balls, d {self.ball_diameter * 1e3:.4g} mm, "
            f"D {self.pitch_diameter * 1e3:.4g} mm, alpha {math.degrees(self.contact_angle):.3g} deg"
        )


def _key(text: str) -> str:
    return re.sub(r"[\s_/]+", "-", text.strip().lower())


@lru_cache(maxsize=1)
def catalogue() -> dict[str, BearingGeometry]:
    """All catalogue bearings by name (loaded once from ``catalogue.csv``)."""
    entries: dict[str, BearingGeometry] = {}
    with resources.files("simulator").joinpath("catalogue.csv").open(newline="") as fh:
        for row in csv.DictReader(fh):
            entries[row["name"]] = BearingGeometry(
                name=row["name"],
                balls=int(row["balls"]),
                ball_diameter=float(row["ball_mm"]) * 1e-3,
                pitch_diameter=float(row["pitch_mm"]) * 1e-3,
                contact_angle=math.radians(float(row["contact_angle_deg"])),
                source=row["source"],
            )
    return entries


@lru_cache(maxsize=1)
def _aliases() -> dict[str, str]:
    table: dict[str, str] = {}
    with resources.files("simulator").joinpath("catalogue.csv").open(newline="") as fh:
        for row in csv.DictReader(fh):
            table[_key(row["name"])] = row["name"]
            for alias in filter(None, row["aliases"].split(";")):
                table[_key(alias)] = row["name"]
    return table


# Manufacturer prefixes and the seal/shield/clearance/cage suffixes that do not change the kinematics.
_MAKERS = r"(skf|fag|ina|nsk|ntn|snr|timken|koyo|jtekt|nachi|zkl|nke|rhp|mrc|fafnir|ucl|generic)"


def lookup_bearing(name: str) -> BearingGeometry:
    """Return the catalogue bearing for a designation, tolerant of the usual spellings.

    Raises
    ------
    UnknownBearingError
        If nothing matches; the message lists close matches.
    """
    key = _key(name)
    table = _aliases()
    if key in table:
        return catalogue()[table[key]]
    stripped = re.sub(rf"^{_MAKERS}-?", "", key)
    if stripped in table:
        return catalogue()[table[stripped]]
    # The basic designation is the leading digit group (6205 in 6205-2RS1/C3, 62052RS, 6205ZZ).
    match = re.match(r"^(\d{3,5})", stripped)
    if match and match.group(1) in table:
        return catalogue()[table[match.group(1)]]
    close = difflib.get_close_matches(stripped, list(table), n=5, cutoff=0.5)
    names = sorted({table[c] for c in close})
    hint = f"; close matches: {', '.join(names)}" if names else ""
    raise UnknownBearingError(
        f"unknown bearing {name!r}{hint} (or give the geometry: --geometry balls=9,ball_mm=7.94,pitch_mm=39.04)"
    )


_GEOMETRY_KEYS = {"balls", "ball_mm", "pitch_mm", "angle_deg"}


def parse_geometry(spec: str) -> BearingGeometry:
    """Parse ``balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0`` into a `BearingGeometry`."""
    values: dict[str, str] = {}
    for part in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or key not in _GEOMETRY_KEYS:
            raise InputError(f"bad geometry item {part!r}: expected one of {sorted(_GEOMETRY_KEYS)} as key=value")
        values[key] = value.strip()
    missing = {"balls", "ball_mm", "pitch_mm"} - set(values)
    if missing:
        raise InputError(f"geometry is missing {', '.join(sorted(missing))}")
    try:
        return BearingGeometry(
            name="custom",
            balls=int(values["balls"]),
            ball_diameter=float(values["ball_mm"]) * 1e-3,
            pitch_diameter=float(values["pitch_mm"]) * 1e-3,
            contact_angle=math.radians(float(values.get("angle_deg", 0.0))),
            source="given on the command line",
        )
    except (ValueError, ValidationError) as exc:
        raise InputError(f"bad geometry {spec!r}: {_first_error(exc)}") from None


def _first_error(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err.get("loc", ())) or "geometry"
        return f"{where}: {err['msg']}"
    return str(exc)
