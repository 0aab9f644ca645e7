"""`autopilot --config AUTOPILOT.toml`: the long-running track-control service (`autopilot.service`).

The configuration file is the autopilot's own (vessel, origin, route, controller and gains, speed,
control rate: `autopilot.config`); endpoints and bus are flags, so the same file drives the bench
(`hil run` writes one from the scenario) and a real ship (docs/field.md):

    autopilot --config my_ship.toml --mode realtime --bus socketcan:can0 \\
        --mavlink udpout:192.0.2.10:14560 --source nmea2000 --can-profile my_gear.toml

Exit status: 0 after SIGINT/SIGTERM (a final midships order is sent first), 2 for a user error (bad
config, port in use, bus that cannot be opened), 1 for a crash. On stderr a stop says "stopping
(SIGINT)" or "stopping (SIGTERM)"; with ``--bench-run`` (set by `hil run`) a SIGTERM is the bench
ending a run that finished, and says "run finished (SIGTERM from the bench)".
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys

from hil.wire.errors import UserError
from hil.wire.node import AUTOPILOT_ADDRESS, ENGINE_ADDRESS
from hil.wire.process import (add_runtime_arguments, apply_realtime_tuning, milliseconds_arg, ms_option, nmea_address,
                         rehearsal_lead)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autopilot", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help="autopilot TOML (see autopilot/config.py, docs/field.md)")
    p.add_argument("--mode", choices=["realtime", "accelerated", "lockstep"], default="realtime")
    p.add_argument("--speed", type=float, default=10.0, help="speed-up factor of --mode accelerated (default 10)")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14560", help="MAVLink endpoint of the plant / HIL link")
    p.add_argument("--gcs", default=None, help="optional ground-station endpoint, e.g. udpout:127.0.0.1:14550")
    p.add_argument("--nmea0183", default=None, metavar="URL",
                   help="a chart plotter's NMEA 0183 (RMB, APB, RMC, XTE; its leg steers NAV mode): "
                        "udpin:HOST:PORT listens for its UDP output (port 10110 by default), tcp:HOST:PORT "
                        "connects to its TCP server; HDT, ROT and RSA go back")
    p.add_argument("--nmea0183-reply", default=None, metavar="HOST:PORT",
                   help="udpin: where HDT, ROT and RSA go (the plotter's NMEA input); default the address "
                        "its sentences come from")
    p.add_argument("--bus", default="udp_multicast", help="CAN bus spec: socketcan:can0, udp_multicast[:PORT], virtual:NAME")
    p.add_argument("--can-profile", default="default", help="CAN profile name or TOML path (default: default)")
    p.add_argument("--source", choices=["nmea2000", "mavlink"], default="nmea2000",
                   help="where position and heading come from (default nmea2000 on CAN)")
    p.add_argument("--address", type=nmea_address, default=AUTOPILOT_ADDRESS,
                   help=f"own NMEA 2000 source address (default {AUTOPILOT_ADDRESS:#04x})")
    p.add_argument("--engine-address", type=nmea_address, default=ENGINE_ADDRESS,
                   help=f"address of the J1939 engine controller the TSC1 speed orders go to "
                        f"(default {ENGINE_ADDRESS:#04x}, J1939's engine #1)")
    p.add_argument("--log", default=None, help="CSV log of every setpoint")
    p.add_argument("--stats", default=None, help="JSON file for counters (and --profile-costs)")
    p.add_argument("--output-phase-ms", type=milliseconds_arg(lambda ms: 0 <= ms <= 100, "0 to 100 ms"),
                   default=None, metavar="MS",
                   help="realtime: send each tick's orders MS after the heading that started it came in "
                        "(a fixed output instant: a steady control period whatever the tick cost), at most "
                        "a quarter of the control period; 0 = as soon as they are computed (default 0.8)")
    p.add_argument("--heading-timeout-ms", type=milliseconds_arg(lambda ms: 0 <= ms <= 600_000, "0 (off) to 600000 ms"),
                   default=None, metavar="MS",
                   help="with no heading for MS (simulated time), order rudder midships, hold the rpm and "
                        "fall back to standby (default 2000, or [alarms] heading_timeout_s; 0 = never); lockstep "
                        "never times out (the plant sets the pace)")
    p.add_argument("--position-timeout-ms", type=milliseconds_arg(lambda ms: 0 <= ms <= 3_600_000, "0 (off) to 3600000 ms"),
                   default=None, metavar="MS",
                   help="with no new position fix for MS (simulated time), alert on stderr and by STATUSTEXT "
                        "and steer on dead reckoning until a fix is back (default 5000, or [alarms] "
                        "position_timeout_s; 0 = never)")
    p.add_argument("--tick-time", choices=["wall", "heading-count"], default="wall",
                   help="realtime/accelerated with --source nmea2000: a tick's time is this process's clock "
                        "(wall, default) or the count of heading frames times the control period "
                        "(heading-count: the control law steps by the nominal period whatever the frames' "
                        "spacing, as a PLC task does; replaying a recorded log then gives the run's orders "
                        "exactly)")
    p.add_argument("--bench-run", action="store_true",
                   help="started by `hil run`: a SIGTERM is the bench ending a finished run (stderr says "
                        "'run finished'); the bench stops an interrupted or failed run with SIGINT")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="tuning parameters (autopilot.params, name = value): loaded at start, written on every "
                        "accepted PARAM_SET; a missing file starts empty")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing on the HIL link and --gcs: FILE holds a passphrase, the key is its "
                        "SHA-256 (MAVProxy's `signing key PASSPHRASE`); unsigned, wrongly signed or replayed "
                        "commands, mission and parameter messages are refused and counted (docs/protocol.md)")
    add_runtime_arguments(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from autopilot.config import load_autopilot_config
    from hil.wire.links import read_signing_key
    from autopilot.service import AutopilotService, ServiceOptions, Stop

    def on_signal(signum, _frame):
        raise Stop(signal.Signals(signum).name)

    service = cpu_limit = None
    try:
        if not args.speed > 0:
            raise UserError(f"--speed must be positive, got {args.speed}")
        config = dataclasses.replace(load_autopilot_config(args.config),
                                     **ms_option("heading_timeout_s", args.heading_timeout_ms, zero=None),
                                     **ms_option("position_timeout_s", args.position_timeout_ms, zero=None))
        from autopilot.plotter_link import parse_reply_address

        reply = parse_reply_address(args.nmea0183_reply) if args.nmea0183_reply else None
        if reply is not None and not (args.nmea0183 or "").startswith("udpin:"):
            raise UserError("--nmea0183-reply goes with --nmea0183 udpin:HOST:PORT (over tcp the replies go back "
                            "on the connection)")
        signing_key = None if args.signing_key is None else read_signing_key(args.signing_key, "autopilot")
        options = ServiceOptions(nmea0183_url=args.nmea0183, nmea0183_reply=reply,mode=args.mode, speed=args.speed, mavlink_url=args.mavlink, bus=args.bus,
                                 can_profile=args.can_profile, source=args.source, address=args.address,
                                 engine_address=args.engine_address, can_rates=dict(args.can_rate),
                                 gcs_url=args.gcs, params_path=args.params, log_path=args.log, stats_path=args.stats,
                                 tick_time=args.tick_time,
                                 profile_costs=args.profile_costs, fault_crash_at_s=args.fault_crash_at,
                                 spin_polls=args.spin_polls, rehearse_s=rehearsal_lead(args),
                                 bench_run=args.bench_run, signing_key=signing_key,
                                 **ms_option("rt_spin_s", args.rt_spin_ms),
                                 **ms_option("output_phase_s", args.output_phase_ms, zero=None))
        cpu_limit = apply_realtime_tuning("autopilot", args)
        service = AutopilotService(config, options)
        service.load_params()
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        service.open()
        return service.run()
    except UserError as exc:
        print(f"autopilot: error: {exc}", file=sys.stderr)
        return 2
    except Stop:
        return 0  # stopped before the loop started: nothing to hand over
    finally:
        if service is not None and hasattr(service, "mav"):
            service.close()
        if cpu_limit is not None:
            cpu_limit.release()


if __name__ == "__main__":
    sys.exit(main())
