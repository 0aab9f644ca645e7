"""Which sensor the autopilot believes, per quantity: the accepted source of heading, rate of turn,
position (with COG/SOG), rudder angle, shaft speed and a chart plotter's leg (129284, 129285 and its
129283 cross-track error), each by NMEA 2000 source address (a bench) or
by ISO NAME (a ship, where addresses move when devices claim anew), and the reference checks a track
pilot makes on receive: heading and course over ground must be true, not magnetic.

Pure: `SourcePolicy.screen(message, source, values, fields, names)` takes one decoded frame, the
64-bit NAMEs the address claims on the bus have shown (address -> NAME), and returns what the pilot
may use of it and why the rest was refused. A configured second heading source
(``heading_secondary``) is returned under ``heading_secondary`` for the heading monitor, never as the
heading; a magnetic one (a compass) is made true first, with the deviation and variation its frame
carries (`true_heading`). A quantity with no configured source is taken from any address: that is what a bench
without a ``[sources]`` table gets, and the autopilot says so on stderr at start.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from hil.wire.angles import wrap_2pi
from hil.wire.errors import ConfigError

QUANTITIES = ("heading", "rate", "position", "rudder", "engine", "heading_secondary", "plotter")
# the profile's semantic signals (hil.wire.codecs.can) and the quantity whose source they need
QUANTITY_OF = {"heading": "heading", "yaw_rate": "rate", "lat": "position", "lon": "position", "cog": "position",
               "sog": "position", "rudder_position": "rudder", "rpm": "engine", "xte": "plotter",
               **{name: "plotter" for name in ("nav_origin_wp", "nav_destination_wp", "nav_destination_lat",
                                               "nav_destination_lon", "nav_bearing_origin_to_destination",
                                               "route_wp0_id", "route_wp0_lat", "route_wp0_lon",
                                               "route_wp1_id", "route_wp1_lat", "route_wp1_lon")}}
# the DBC fields that say which north a frame refers to (the shipped DBC: 0 true, 1 magnetic)
REFERENCE_FIELDS = {"heading": "Reference", "cog": "CogReference"}
TRUE_REFERENCE = 0
MAGNETIC_REFERENCE = 1


@dataclass(frozen=True)
class SourceSpec:
    """One accepted source: an address 0..253, or an ISO NAME (64-bit) whose current address counts."""

    address: int | None = None
    name: int | None = None

    def matches(self, source: int, names: Mapping[int, int]) -> bool:
        if self.name is not None:
            return names.get(source) == self.name
        return source == self.address

    def to_toml(self) -> str:
        return f'"name:{self.name:#018x}"' if self.name is not None else f"{self.address:#04x}"


@dataclass(frozen=True)
class Screened:
    """What may be used of one frame (`values`), the quantities refused (`refused`, each with its
    reason: ``source`` or ``reference``) and the second heading source's reading, if it was one."""

    values: dict
    refused: tuple = ()
    heading_secondary: float | None = None


@dataclass(frozen=True)
class SourcePolicy:
    sources: Mapping[str, SourceSpec] = field(default_factory=dict)

    @property
    def configured(self) -> bool:
        return bool(self.sources)

    @property
    def uses_names(self) -> bool:
        return any(spec.name is not None for spec in self.sources.values())

    def screen(self, source: int | None, values: Mapping, fields: Mapping | None = None,
               names: Mapping[int, int] | None = None) -> Screened:
        """One decoded frame from `source` (None: an 11-bit vendor frame, which has no source address:
        its identifier names its sender, so the profile's DBC has decided already, and it is taken).
        `fields` are the frame's DBC fields (for the reference checks; None skips them), `names`
        address -> NAME as int."""
        names = names or {}
        kept: dict = {}
        refused: list = []
        secondary = None
        second = self.sources.get("heading_secondary")
        for semantic, value in values.items():
            quantity = QUANTITY_OF.get(semantic)
            if quantity is None:
                kept[semantic] = value
                continue
            spec = self.sources.get(quantity)
            if semantic == "heading" and second is not None and source is not None and second.matches(source, names):
                if not (spec is not None and spec.matches(source, names)):
                    secondary = true_heading(value, fields)  # the monitor's second opinion, made true
                    continue
            if spec is not None and source is not None and not spec.matches(source, names):
                refused.append((quantity, "source"))
                continue
            ref_field = REFERENCE_FIELDS.get(semantic)
            if ref_field is not None and fields and fields.get(ref_field) not in (None, TRUE_REFERENCE):
                refused.append((quantity, "reference"))
                continue
            kept[semantic] = value
        return Screened(kept, tuple(refused), secondary)


def true_heading(value: float | None, fields: Mapping | None) -> float | None:
    """A 127250 heading as true: a magnetic one (``Reference`` 1) plus its ``Deviation`` and
    ``Variation`` (each 0 when not available), as NMEA 2000 defines them; a true one, or one without
    its fields, as it is."""
    if value is None or not fields or fields.get(REFERENCE_FIELDS["heading"]) != MAGNETIC_REFERENCE:
        return value
    return wrap_2pi(value + (fields.get("Deviation") or 0.0) + (fields.get("Variation") or 0.0))


def _source_spec(path, key: str, value) -> SourceSpec:
    if isinstance(value, bool):
        raise ConfigError(path, f"sources.{key}", f"expected an address 0..253 or \"name:0x...\", got {value!r}")
    if isinstance(value, int):
        if not 0 <= value <= 253:
            raise ConfigError(path, f"sources.{key}", f"expected an address 0..253, got {value}")
        return SourceSpec(address=value)
    if isinstance(value, str) and value.startswith("name:"):
        try:
            name = int(value[5:], 0)
        except ValueError:
            name = -1
        if not 0 <= name < 1 << 64:
            raise ConfigError(path, f"sources.{key}", f"expected \"name:\" and a 64-bit ISO NAME (hex), got {value!r}")
        return SourceSpec(name=name)
    raise ConfigError(path, f"sources.{key}", f"expected an address 0..253 or \"name:0x...\", got {value!r}")


def source_policy_from_table(table: Mapping | None, path="<config>") -> SourcePolicy:
    """A `SourcePolicy` from a ``[sources]`` table: ``heading``, ``rate`` (default: the heading's),
    ``position``, ``rudder``, ``engine``, ``heading_secondary``, ``plotter``, each an address or ``"name:0x..."``."""
    if not table:
        return SourcePolicy()
    if not isinstance(table, Mapping):
        raise ConfigError(path, "sources", "expected a table")
    unknown = sorted(set(table) - set(QUANTITIES))
    if unknown:
        raise ConfigError(path, f"sources.{unknown[0]}", f"unknown quantity; expected one of {', '.join(QUANTITIES)}")
    specs = {key: _source_spec(path, key, value) for key, value in table.items()}
    if "heading" in specs and "rate" not in specs:
        specs["rate"] = specs["heading"]  # a gyro sends both
    if "heading_secondary" in specs and specs.get("heading") == specs["heading_secondary"]:
        raise ConfigError(path, "sources.heading_secondary", "must be another source than sources.heading")
    return SourcePolicy(specs)


def source_policy_to_toml(policy: SourcePolicy) -> str:
    """The ``[sources]`` table of a policy (empty string when none is configured)."""
    if not policy.configured:
        return ""
    lines = ["[sources]  # the accepted source of each quantity: an address, or \"name:0x...\" (ISO NAME)"]
    lines += [f"{key} = {policy.sources[key].to_toml()}" for key in QUANTITIES if key in policy.sources]
    return "\n".join(lines) + "\n"
