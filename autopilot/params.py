"""The autopilot's tuning parameters, pure: the declared table (`PARAMS`: MAVLink name, the
configuration field it sets, unit, range), `apply(autopilot, name, value)` that changes a running
`autopilot.core.Autopilot` so the next tick uses the new value, and the `--params FILE` format
(TOML, `name = value`; `read_params_file` / `params_file_text`). A ground station reads and sets
them with PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET (`autopilot.service`), each answered
with PARAM_VALUE; an unknown name, a value out of its range or not finite is refused (the value
stays, the answer carries it unchanged, and a STATUSTEXT says why).

Names are at most 16 characters (MAVLink's param_id). A timeout of 0 means never.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from dataclasses import dataclass

from hil.wire.errors import ConfigError


@dataclass(frozen=True)
class ParamSpec:
    name: str     # MAVLink param_id, <= 16 characters
    field: str    # dotted AutopilotConfig field: "smc.k0", "los_radius_lpp", "speed.setpoint_mps"
    unit: str
    min_value: float
    max_value: float
    doc: str

    def __post_init__(self):
        if len(self.name) > 16:
            raise ValueError(f"parameter name over 16 characters: {self.name}")


def _gains(prefix: str, field_prefix: str, specs) -> list:
    return [ParamSpec(f"{prefix}_{n.upper()}", f"{field_prefix}.{n}", unit, lo, hi, doc)
            for n, unit, lo, hi, doc in specs]


PARAMS: dict[str, ParamSpec] = {p.name: p for p in [
    *_gains("SMC", "smc", [
        ("k0", "1/m", 0.0, 1.0, "slope of the atan track-error term"),
        ("k1", "rad", 0.0, 1.0, "bound of the approach angle (k1 pi/2)"),
        ("k2", "1/m", 0.0, 10.0, "slope of the tanh in f1"),
        ("k3", "m/s", 0.0, 10.0, "rate bound of the integral J"),
        ("k4", "rad", 0.0, 0.5, "bound of the crab-angle term"),
        ("kI", "1/m", 1e-6, 1.0, "scale of the integral inside tanh"),
        ("k5", "rad/s", 0.0, 1.0, "rate bound of the f2 layer"),
        ("k6", "1/s", 0.0, 1.0, "rate of the f3 layer"),
        ("p", "s", 0.0, 1000.0, "proportional feedback of eq. 13"),
        ("eps", "rad/s", 0.0, 0.1, "switching gain of eq. 13"),
        ("phi", "rad/s^2", 1e-6, 0.1, "boundary layer of sat(f4/Phi)")]),
    *_gains("PID", "pid", [
        ("kp", "rad/rad", 0.0, 50.0, "heading error gain"),
        ("ki", "1/s", 0.0, 1.0, "heading error integral gain"),
        ("kd", "s", 0.0, 500.0, "yaw-rate damping")]),
    ParamSpec("ILOS_KAPPA", "ilos.kappa", "m/s", 1e-3, 20.0, "integral gain of integral LOS"),
    ParamSpec("ILOS_LOOKAHEAD", "ilos.lookahead_lpp", "Lpp", 0.1, 10.0, "lookahead distance"),
    ParamSpec("LOS_RADIUS_LPP", "los_radius_lpp", "Lpp", 0.1, 20.0, "LOS circle about the ship"),
    ParamSpec("WP_RADIUS_LPP", "switch_radius_lpp", "Lpp", 0.1, 20.0, "waypoint switching circle"),
    ParamSpec("SPD_SETPOINT", "speed.setpoint_mps", "m/s", 0.1, 30.0, "speed over ground to hold (speed mode)"),
    ParamSpec("SPD_KP", "speed.kp_rpm_per_mps", "rpm/(m/s)", 0.0, 1000.0, "speed loop proportional gain"),
    ParamSpec("SPD_KI", "speed.ki_rpm_per_m", "rpm/m", 0.0, 100.0, "speed loop integral gain"),
    ParamSpec("HDG_TIMEOUT", "heading_timeout_s", "s", 0.0, 60.0, "heading lost after this (0: never)"),
    ParamSpec("POS_TIMEOUT", "position_timeout_s", "s", 0.0, 600.0, "position lost after this (0: never)"),
    ParamSpec("POS_FALLBACK", "position_fallback_s", "s", 0.0, 3600.0, "TRACK/NAV -> HEADING after this (0: never)"),
    ParamSpec("PLT_TIMEOUT", "plotter_timeout_s", "s", 0.0, 600.0, "plotter's leg lost after this (0: never)"),
    ParamSpec("PLT_FALLBACK", "plotter_fallback_s", "s", 0.0, 3600.0, "NAV -> HEADING after this (0: never)"),
    # the track-control alerts' limits (autopilot.alarms.AlertLimits; 0: that alert never)
    *[ParamSpec(name, f"alerts.{attr}", unit, lo, hi, doc) for name, attr, unit, lo, hi, doc in (
        ("ALRT_XTE_M", "off_track_m", "m", 0.0, 10000.0, "off_track: abs(XTE) over this"),
        ("ALRT_HDG_DEG", "off_heading_deg", "deg", 0.0, 180.0, "off_heading: heading from its order beyond this"),
        ("ALRT_HDG_S", "off_heading_delay_s", "s", 0.0, 3600.0, "off_heading: ... for this long"),
        ("ALRT_CRS_DEG", "course_difference_deg", "deg", 0.0, 180.0, "course_difference: heading from track course"),
        ("ALRT_CRS_S", "course_difference_delay_s", "s", 0.0, 3600.0, "course_difference: ... for this long"),
        ("ALRT_RUD_DEG", "steering_limit_deg", "deg", 0.0, 90.0, "steering_failure: rudder from order beyond this"),
        ("ALRT_RUD_S", "steering_delay_s", "s", 0.0, 600.0, "steering_failure: ... for this long"),
        ("ALRT_RUDFB_S", "rudder_feedback_timeout_s", "s", 0.0, 600.0, "steering_failure: no rudder feedback"),
        ("ALRT_RPM", "propulsion_limit_rpm", "rpm", 0.0, 10000.0, "propulsion_failure: shaft from order beyond"),
        ("ALRT_RPM_S", "propulsion_delay_s", "s", 0.0, 3600.0, "propulsion_failure: ... for this long"),
        ("ALRT_RPMFB_S", "shaft_feedback_timeout_s", "s", 0.0, 600.0, "propulsion_failure: no shaft feedback"),
        ("ALRT_SPD_MPS", "low_speed_mps", "m/s", 0.0, 30.0, "low_speed: speed over ground under this"),
        ("ALRT_SPD_S", "low_speed_delay_s", "s", 0.0, 3600.0, "low_speed: ... for this long"),
        ("ALRT_LINK_S", "plant_link_timeout_s", "s", 0.0, 600.0, "plant_link_lost: nothing for this long"),
        ("ALRT_REPEAT_S", "alarm_repeat_s", "s", 0.0, 3600.0, "an unacknowledged alarm repeated this often"),
        ("ALRT_BACKUP_S", "backup_navigator_s", "s", 0.0, 3600.0, "unacknowledged this long: back-up navigator"))],
]}
NAMES = tuple(PARAMS)


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def value_of(autopilot, name: str) -> float:
    """The value in force (timeouts: None reads 0)."""
    spec = PARAMS[name]
    if spec.field.startswith("speed."):
        value = getattr(autopilot.speed.order, spec.field.split(".", 1)[1])
    else:
        value = _get(autopilot.config, spec.field)
    return 0.0 if value is None else float(value)


def check(name, value) -> str | None:
    """Why `name = value` is refused (None: it is fine)."""
    spec = PARAMS.get(name)
    if spec is None:
        return "unknown parameter"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "not a finite number"
    if not spec.min_value <= value <= spec.max_value:
        return f"out of range {spec.min_value:g}..{spec.max_value:g} {spec.unit}"
    return None


def apply(autopilot, name: str, value: float) -> str | None:
    """Set parameter `name` on a running autopilot (the next tick uses it); the reason when refused."""
    reason = check(name, value)
    if reason:
        return reason
    spec = PARAMS[name]
    value = float(value)
    cfg = autopilot.config
    if spec.field.startswith("speed."):
        attr = spec.field.split(".", 1)[1]
        order = autopilot.speed.order
        if attr == "setpoint_mps" and order.mode != "speed":
            return "the speed order is a fixed rpm"
        if attr == "setpoint_mps":
            new = dataclasses.replace(order, setpoint_mps=value,
                                      feedforward_rpm=order.feedforward_rpm * value / order.setpoint_mps)
            if not new.feedforward_rpm <= cfg.rpm_max:
                return "over the shaft limit"
        else:
            new = dataclasses.replace(order, **{attr: value})
        autopilot.speed.order = new
        return None
    if "." in spec.field:
        group, attr = spec.field.split(".")
        gains = dataclasses.replace(getattr(cfg, group), **{attr: value})
        cfg = dataclasses.replace(cfg, **{group: gains})
    else:
        timeout = spec.field.endswith("_s")
        cfg = dataclasses.replace(cfg, **{spec.field: (value or None) if timeout else value})
    autopilot.reconfigure(cfg)
    return None


def read_params_file(path) -> dict:
    """`name = value` pairs of a --params file; a missing file is an empty table (the first run).
    Unknown names and refused values are ConfigErrors naming the file and the name."""
    path = pathlib.Path(path)
    if not path.exists():
        return {}
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(path, "", f"not a parameter file ({exc})") from None
    for name, value in data.items():
        reason = check(name, value)
        if reason:
            raise ConfigError(path, name, reason)
    return {name: float(value) for name, value in data.items()}


def params_file_text(values: dict) -> str:
    lines = ["# autopilot parameters (written by the autopilot on every accepted PARAM_SET)"]
    lines += [f"{name} = {float(value)!r}" for name, value in sorted(values.items())]
    return "\n".join(lines) + "\n"
