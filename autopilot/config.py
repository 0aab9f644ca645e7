"""The autopilot's own configuration file (field integration: no plant model, no scenario), and the
gain-table parsing the bench shares when it builds an `AutopilotConfig` from a scenario.

    [vessel]     lpp_m, rudder_limit_deg, rpm_max, rudder_rate_degps (optional: the gear's rated rate, the
                 steering monitor's model)
    [origin]     lat_deg, lon_deg                      geodetic origin of the local NED frame
    [route]      waypoints_ne_m = [[n, e], ...] or waypoints_latlon_deg = [[lat, lon], ...];
                 switch_radius_lpp, los_radius_lpp, wheel_over, turn_radius_m, wheel_over_lag_s,
                 course_change_indication_s
    [controller] kind = "smc" | "pid" | "ilos"; gain tables [controller.smc], [controller.pid],
                 [controller.ilos] (+ [controller.ilos.pid]); unknown gain names are errors
    [speed]      mode = "rpm" (rpm = ...) or "speed" (setpoint_mps, feedforward_rpm, kp_rpm_per_mps,
                 ki_rpm_per_m)
    [control]    rate_hz (default 10), velocity_tau_s, yaw_rate_tau_s
    [navigation] filter = "kalman" | "lowpass"; the declared sensor noise the Kalman filter is tuned
                 from (gnss_position_noise_m, gnss_sog_noise_mps, gnss_cog_noise_deg, gnss_latency_s,
                 heading_noise_deg, yaw_rate_noise_degps) and its settings (autopilot.navigation.
                 NavigationConfig); unknown names are errors
    [alarms]     heading_timeout_s (default 2), position_timeout_s (default 5): the fall-backs'
                 timeouts (`autopilot.alarms`), position_fallback_s (default 30: TRACK/NAV -> HEADING,
                 `autopilot.modes`), 0 = never; the process's flags override the first two;
                 heading_monitor_deg (default 5, 0 = off), heading_monitor_delay_s (default 5);
                 plotter_timeout_s (default 5: alert plotter_lost), plotter_fallback_s (default 10:
                 NAV -> HEADING), for a chart plotter's leg (`autopilot.plotter`);
                 the track-control alerts' limits (`autopilot.alarms.AlertLimits`: off_track_m, ...,
                 alarm_repeat_s, backup_navigator_s; 0 = never)
    [sources]    the accepted source of each quantity (`autopilot.sources`): heading, rate, position,
                 rudder, engine, heading_secondary, plotter (129284/129285/129283); an address (0x10) or "name:0x..." (ISO NAME);
                 a quantity left out is taken from any source
    [modes]      start_mode = "track" (default) | "standby" | "heading" | "nav"
    [[operator]] the operator timeline (t_s, action, ...), as in a scenario (`hil.wire.scenario.parse_operator`)

Every error is a `hil.wire.errors.ConfigError` naming the file and the dotted field. Other tables (e.g. the
process engineer's [wire]) are left to their owners and not rejected here.
"""

from __future__ import annotations

import dataclasses
import math

from hil.wire.errors import ConfigError
from hil.wire.scenario import MODE_NAMES, operator_to_toml, parse_operator, parse_origin, parse_waypoints
from hil.wire.schema import Table, read_toml

from autopilot.alarms import AlertLimits
from autopilot.core import CONTROLLER_KINDS, AutopilotConfig
from autopilot.ilos import IlosGains
from autopilot.navigation import FILTER_KINDS, NavigationConfig
from autopilot.pid import PidGains
from autopilot.smc import SmcGains
from autopilot.sources import source_policy_from_table, source_policy_to_toml
from autopilot.speed import SpeedOrder

GAIN_CLASSES = {"smc": SmcGains, "pid": PidGains, "ilos": IlosGains}


def gains_from_table(cls, table: dict | None, source, prefix: str, base=None):
    """A gains dataclass from a TOML table: unknown names and wrong types raise ConfigError naming
    `prefix.name`; fields not given keep `base`'s values (or the class defaults)."""
    base = base if base is not None else cls()
    if not table:
        return base
    if not isinstance(table, dict):
        raise ConfigError(source, prefix, "expected a table of gains")
    t = Table(source, prefix, table)
    changes = {}
    for f in dataclasses.fields(cls):
        if not t.has(f.name):
            continue
        current = getattr(base, f.name)
        if dataclasses.is_dataclass(current):
            changes[f.name] = gains_from_table(type(current), t.raw(f.name), source, t.key(f.name), current)
        elif isinstance(current, bool):
            changes[f.name] = t.boolean(f.name)
        else:
            changes[f.name] = t.number(f.name, min_value=0.0)
    t.finish(known=[f.name for f in dataclasses.fields(cls)], what="gain")
    gains = dataclasses.replace(base, **changes)
    if isinstance(gains, SmcGains) and not gains.kI > 0:
        raise ConfigError(source, f"{prefix}.kI", "expected a positive integral scale")
    if isinstance(gains, IlosGains) and not (gains.kappa > 0 and gains.lookahead_lpp > 0):
        raise ConfigError(source, f"{prefix}.kappa", "kappa and lookahead_lpp must be positive")
    return gains


def navigation_from_table(table: dict | None, source, prefix: str = "navigation") -> NavigationConfig:
    """A NavigationConfig from a `[navigation]` table (autopilot file or scenario): unknown names,
    wrong types and out-of-range values raise ConfigError naming `prefix.name`."""
    t = Table(source, prefix, table or {})
    kw = {}
    for f in dataclasses.fields(NavigationConfig):
        if f.name == "filter":
            kw[f.name] = t.string(f.name, f.default, choices=FILTER_KINDS)
        elif isinstance(f.default, bool):
            kw[f.name] = t.boolean(f.name, f.default)
        else:
            kw[f.name] = t.number(f.name, f.default, min_value=0.0)
    t.finish()
    try:
        return NavigationConfig(**kw)
    except ValueError as exc:
        name = str(exc).split(" ", 1)[0]
        raise ConfigError(source, name if name.startswith(prefix) else prefix, str(exc)) from None


def navigation_to_toml(config: NavigationConfig) -> list:
    """The `[navigation]` lines `navigation_from_table` reads back into an equal config."""
    return ["[navigation]"] + [f"{f.name} = {_toml_value(getattr(config, f.name))}"
                               for f in dataclasses.fields(NavigationConfig)]


def all_gains(tables: dict, source, prefix: str = "controller") -> dict:
    """{"smc": SmcGains, "pid": PidGains, "ilos": IlosGains} from the raw [controller.*] tables."""
    return {kind: gains_from_table(GAIN_CLASSES[kind], tables.get(kind), source, f"{prefix}.{kind}")
            for kind in CONTROLLER_KINDS}


def load_autopilot_config(path) -> AutopilotConfig:
    data = read_toml(path)
    if "vessel" not in data and "scenario" in data:
        # the mistake a new user makes first: the bench's scenario file is not the autopilot's config
        raise ConfigError(path, "vessel", "missing: this is a scenario file ([scenario], [ship]), not an autopilot "
                          f"config; make one from it with `hil autopilot-config {path} -o out/autopilot.toml` "
                          "and start `autopilot --config out/autopilot.toml`")
    root = Table(path, "", data)

    ve = root.table("vessel")
    lpp = ve.number("lpp_m", positive=True)
    rudder_limit = math.radians(ve.number("rudder_limit_deg", positive=True, max_value=90.0))
    rpm_max = ve.number("rpm_max", positive=True)
    rudder_rate = ve.number("rudder_rate_degps", None, positive=True)
    ve.finish()

    origin = parse_origin(root)

    rt = root.table("route")
    waypoints = parse_waypoints(rt, origin)
    route_kw = dict(switch_radius_lpp=rt.number("switch_radius_lpp", 1.0, positive=True),
                    los_radius_lpp=rt.number("los_radius_lpp", 1.0, positive=True),
                    wheel_over=rt.boolean("wheel_over", False),
                    turn_radius_m=rt.number("turn_radius_m", None, positive=True),
                    wheel_over_lag_s=rt.number("wheel_over_lag_s", 0.0, min_value=0.0),
                    course_change_indication_s=rt.number("course_change_indication_s", 60.0, min_value=60.0))
    if route_kw["wheel_over"] and route_kw["turn_radius_m"] is None:
        raise ConfigError(path, "route.turn_radius_m", "required when route.wheel_over = true")
    rt.finish()

    ct = root.table("controller")
    kind = ct.string("kind", choices=CONTROLLER_KINDS)
    tables = {k: ct.raw(k, None) for k in CONTROLLER_KINDS}
    ct.finish()
    gains = all_gains(tables, path)

    sp = root.table("speed")
    mode = sp.string("mode", choices=("rpm", "speed"))
    if mode == "rpm":
        speed = SpeedOrder(mode="rpm", rpm=sp.number("rpm", positive=True, max_value=rpm_max))
    else:
        speed = SpeedOrder(mode="speed", setpoint_mps=sp.number("setpoint_mps", positive=True),
                           feedforward_rpm=sp.number("feedforward_rpm", positive=True, max_value=rpm_max),
                           kp_rpm_per_mps=sp.number("kp_rpm_per_mps", 60.0, min_value=0.0),
                           ki_rpm_per_m=sp.number("ki_rpm_per_m", 0.45, min_value=0.0))
    sp.finish()

    co = root.table("control", {})
    rate = co.number("rate_hz", 10.0, positive=True, max_value=1000.0)
    vel_tau = co.number("velocity_tau_s", 2.0, min_value=0.0)
    rate_tau = co.number("yaw_rate_tau_s", 1.0, min_value=0.0)
    co.finish()

    navigation = navigation_from_table(root.raw("navigation", {}), path)

    al = root.table("alarms", {})
    timeouts = {name: al.number(name, default, min_value=0.0) or None
                for name, default in (("heading_timeout_s", 2.0), ("position_timeout_s", 5.0),
                                      ("position_fallback_s", 30.0), ("plotter_timeout_s", 5.0),
                                      ("plotter_fallback_s", 10.0))}
    timeouts["heading_monitor_deg"] = al.number("heading_monitor_deg", 5.0, min_value=0.0, max_value=180.0) or None
    timeouts["heading_monitor_delay_s"] = al.number("heading_monitor_delay_s", 5.0, min_value=0.0)
    defaults = AlertLimits()
    timeouts["alerts"] = AlertLimits(**{f.name: al.number(f.name, getattr(defaults, f.name) or 0.0, min_value=0.0)
                                        for f in dataclasses.fields(AlertLimits)})
    al.finish()
    timeouts["sources"] = source_policy_from_table(root.raw("sources", None), path)

    mo = root.table("modes", {})
    start_mode = mo.string("start_mode", "track", choices=MODE_NAMES)
    mo.finish()
    operator = parse_operator(root, origin)

    return AutopilotConfig(waypoints_ne_m=waypoints, origin=origin, lpp_m=lpp, rudder_limit_rad=rudder_limit,
                           rpm_max=rpm_max, speed=speed, controller=kind, smc=gains["smc"], pid=gains["pid"],
                           ilos=gains["ilos"], control_period_s=1.0 / rate, velocity_tau_s=vel_tau,
                           yaw_rate_tau_s=rate_tau, navigation=navigation,
                           rudder_rate_radps=math.radians(rudder_rate) if rudder_rate else None, start_mode=start_mode, operator=operator,
                           **timeouts, **route_kw)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def autopilot_config_to_toml(config: AutopilotConfig) -> str:
    """The TOML text `load_autopilot_config` reads back into an equal config (the bench writes one for
    the autopilot process from a scenario)."""
    lines = ["# autopilot configuration (written by shiphil)", "[vessel]",
             f"lpp_m = {_toml_value(float(config.lpp_m))}",
             f"rudder_limit_deg = {_toml_value(math.degrees(config.rudder_limit_rad))}",
             f"rpm_max = {_toml_value(float(config.rpm_max))}",
             *([f"rudder_rate_degps = {_toml_value(math.degrees(config.rudder_rate_radps))}"]
               if config.rudder_rate_radps else []), "", "[origin]",
             f"lat_deg = {_toml_value(float(config.origin.lat_deg))}",
             f"lon_deg = {_toml_value(float(config.origin.lon_deg))}", "", "[route]",
             f"waypoints_ne_m = {_toml_value([list(p) for p in config.waypoints_ne_m])}",
             f"switch_radius_lpp = {_toml_value(float(config.switch_radius_lpp))}",
             f"los_radius_lpp = {_toml_value(float(config.los_radius_lpp))}",
             f"wheel_over = {_toml_value(config.wheel_over)}"]
    if config.turn_radius_m is not None:
        lines.append(f"turn_radius_m = {_toml_value(float(config.turn_radius_m))}")
    lines += [f"wheel_over_lag_s = {_toml_value(float(config.wheel_over_lag_s))}",
              f"course_change_indication_s = {_toml_value(float(config.course_change_indication_s))}",
              "", "[controller]", f"kind = {_toml_value(config.controller)}"]
    for kind in CONTROLLER_KINDS:
        gains = getattr(config, kind)
        lines += ["", f"[controller.{kind}]"]
        nested = []
        for f in dataclasses.fields(gains):
            value = getattr(gains, f.name)
            if dataclasses.is_dataclass(value):
                nested.append((f.name, value))
            else:
                lines.append(f"{f.name} = {_toml_value(value)}")
        for name, value in nested:
            lines += ["", f"[controller.{kind}.{name}]"]
            lines += [f"{g.name} = {_toml_value(getattr(value, g.name))}" for g in dataclasses.fields(value)]
    s = config.speed
    lines += ["", "[speed]", f"mode = {_toml_value(s.mode)}"]
    if s.mode == "rpm":
        lines.append(f"rpm = {_toml_value(float(s.rpm))}")
    else:
        lines += [f"setpoint_mps = {_toml_value(float(s.setpoint_mps))}",
                  f"feedforward_rpm = {_toml_value(float(s.feedforward_rpm))}",
                  f"kp_rpm_per_mps = {_toml_value(float(s.kp_rpm_per_mps))}",
                  f"ki_rpm_per_m = {_toml_value(float(s.ki_rpm_per_m))}"]
    lines += ["", "[control]", f"rate_hz = {_toml_value(1.0 / config.control_period_s)}",
              f"velocity_tau_s = {_toml_value(float(config.velocity_tau_s))}",
              f"yaw_rate_tau_s = {_toml_value(float(config.yaw_rate_tau_s))}", "", "[alarms]  # 0 = never",
              f"heading_timeout_s = {_toml_value(float(config.heading_timeout_s or 0.0))}",
              f"position_timeout_s = {_toml_value(float(config.position_timeout_s or 0.0))}",
              f"heading_monitor_deg = {_toml_value(float(config.heading_monitor_deg or 0.0))}",
              f"heading_monitor_delay_s = {_toml_value(float(config.heading_monitor_delay_s))}",
              f"position_fallback_s = {_toml_value(float(config.position_fallback_s or 0.0))}",
              f"plotter_timeout_s = {_toml_value(float(config.plotter_timeout_s or 0.0))}",
              f"plotter_fallback_s = {_toml_value(float(config.plotter_fallback_s or 0.0))}",
              *[f"{f.name} = {_toml_value(float(getattr(config.alerts, f.name) or 0.0))}"
                for f in dataclasses.fields(AlertLimits)], "",
              "[modes]", f"start_mode = {_toml_value(config.start_mode)}", ""]
    sources = source_policy_to_toml(config.sources)
    lines += navigation_to_toml(config.navigation) + [""]
    if sources:
        lines += [sources]
    return "\n".join(lines) + operator_to_toml(config.operator)
