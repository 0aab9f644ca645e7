"""`plant-emulator SCENARIO`: the ship of a scenario on the wire (see `plant_emulator.emulator`).

Example (two terminals; `hil run` does this for you and writes the autopilot's config file
`autopilot.toml` from the scenario, see docs/bench.md):

    plant-emulator scenarios/seed_route.toml --mode lockstep --mavlink udpin:127.0.0.1:14560 \\
        --bus udp_multicast --out out/plant
    autopilot --config out/demo/autopilot.toml --mode lockstep --mavlink udpout:127.0.0.1:14560 \\
        --bus udp_multicast

The plant starts first (it listens, prints LISTENING) and begins when the autopilot's HEARTBEAT arrives;
with `--no-wait-peer` (a device under test that speaks only CAN, realtime or accelerated) it begins at once.

Exit status: 0 at the end of the run, 2 for a user error (bad scenario, port in use, bus that cannot be
opened, no autopilot), 1 for a crash, 143 when stopped by SIGTERM (partial results are written).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys

from hil.wire.errors import UserError
from hil.wire.process import (StopRequested, add_runtime_arguments, apply_realtime_tuning, ms_option, nmea_address,
                         rehearsal_lead)


class _Stopped(StopRequested):
    """Raised by the signal handler to leave the run (never swallowed by an ``except Exception``)."""


def _on_signal(signum, _frame):
    raise _Stopped(signal.Signals(signum).name)


def with_faults_file(scenario, path):
    """The scenario with the [[faults]] of the TOML file `path` after its own, validated (a bad entry
    is a ConfigError naming the file and ``faults[i].field``)."""
    from hil.wire.scenario import read_toml
    from plant_emulator.faults import parse_faults

    extra = read_toml(path).get("faults", [])
    parse_faults(extra, path)
    return dataclasses.replace(scenario, faults=tuple(scenario.faults) + tuple(extra))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plant-emulator", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML (ship, start, environment, [sensors])")
    p.add_argument("--mode", choices=["realtime", "accelerated", "lockstep"], default="lockstep")
    p.add_argument("--speed", type=float, default=10.0, help="speed-up factor of --mode accelerated (default 10)")
    p.add_argument("--mavlink", default="udpin:127.0.0.1:14560", help="MAVLink endpoint (the autopilot connects here)")
    p.add_argument("--bus", default="udp_multicast", help="CAN bus spec: socketcan:vcan0, udp_multicast[:PORT], virtual:NAME")
    p.add_argument("--can-profile", default="default", help="CAN profile name or TOML path (default: default)")
    p.add_argument("--orders", choices=["can", "mavlink"], default="can", help="which orders drive the gear and engine")
    p.add_argument("--source", choices=["all", "nmea2000", "mavlink"], default="all",
                   help="where the autopilot reads position and heading (its --source): nmea2000 = MAVLink "
                        "carries only HIL_STATE_QUATERNION, the tick marker (HIL_GPS and RAW_RPM would go "
                        "unread); mavlink or all (default: an autopilot we know nothing of) = also HIL_GPS "
                        "and RAW_RPM. CAN carries every reading either way")
    p.add_argument("--out", default="out/plant", help="directory for states.csv, can.log, mavlink.tlog, plant_stats.json")
    p.add_argument("--lockstep-timeout", type=float, default=2.0, help="seconds to wait for one tick's answer")
    p.add_argument("--peer-timeout", type=float, default=30.0, help="seconds to wait for the autopilot's HEARTBEAT")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds (default: the scenario's duration_s)")
    p.add_argument("--progress-every", type=float, default=10.0, help="simulated seconds between PROGRESS lines")
    p.add_argument("--address", type=nmea_address, default=None, help="own NMEA 2000 source address (default 0x10)")
    p.add_argument("--autopilot-address", type=nmea_address, default=None, help="the autopilot's source address (default 0x20)")
    p.add_argument("--faults", default=None, metavar="FILE",
                   help="a TOML file of [[faults]] tables added to the scenario's own (docs/faults.md); the "
                        "pytest plugin's shiphil_fault writes one")
    p.add_argument("--no-wait-peer", action="store_true",
                   help="start at once instead of waiting for the autopilot's MAVLink HEARTBEAT: a device under "
                        "test that speaks only CAN (realtime or accelerated; lockstep needs shiphil's handshake)")
    p.add_argument("--engine-address", type=nmea_address, default=None,
                   help="address the emulated J1939 engine controller claims; TSC1 speed orders to it are obeyed "
                        "(default 0x00, J1939's engine #1)")
    p.add_argument("--checkpoint", action="store_true",
                   help="realtime/accelerated: flush can.log, mavlink.tlog and states.csv and write "
                        "plant_checkpoint.json every simulated second, so a killed plant can be resumed (--resume)")
    p.add_argument("--resume", action="store_true",
                   help="continue a killed plant's run in --out from its plant_checkpoint.json: the logs "
                        "appended, the ship carried over the outage with the gear and shaft held (docs/faults.md)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing on the HIL link: FILE holds a passphrase, the key is its SHA-256 (the "
                        "autopilot's --signing-key file); every message sent is signed, and orders unsigned, "
                        "wrongly signed or replayed are refused and counted (docs/protocol.md)")
    p.add_argument("--device-address", type=device_address_arg, action="append", default=[], metavar="KEY=ADDR",
                   help="move one of the plant's other devices (gyro 0x12, gnss 0x14, compass 0x13: docs/protocol.md, "
                        "device map) to ADDR; repeatable")
    add_runtime_arguments(p)
    return p


def device_address_arg(text: str) -> tuple[str, int]:
    """``KEY=ADDR`` of --device-address: a device key and an address 0..253."""
    key, sep, value = text.partition("=")
    if not sep or key not in ("gyro", "gnss", "compass"):
        raise argparse.ArgumentTypeError(f"expected gyro=ADDR, gnss=ADDR or compass=ADDR, got {text!r}")
    return key, nmea_address(value)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not (args.speed > 0):
        print("plant-emulator: error: --speed must be positive", file=sys.stderr)
        return 2
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        print(f"plant-emulator: error: --duration must be a positive number of seconds, got {args.duration}",
              file=sys.stderr)
        return 2
    if args.no_wait_peer and args.mode == "lockstep":
        print("plant-emulator: error: --no-wait-peer needs --mode realtime or accelerated: lockstep steps only when "
              "the autopilot has answered each tick over MAVLink (shiphil's handshake), which a device under test "
              "does not do", file=sys.stderr)
        return 2
    if (args.checkpoint or args.resume) and args.mode == "lockstep":
        print("plant-emulator: error: --checkpoint and --resume need --mode realtime or accelerated (a lockstep "
              "run cannot lose its plant: the autopilot answers each of its ticks)", file=sys.stderr)
        return 2
    emulator = bus = cpu_limit = None
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    try:
        # the bus first, before the plant's own imports: from LISTENING on, whatever an autopilot sends
        # reaches us (its claim, its ISO Request), so `hil run` may start it now, and the start-up
        # frames of can.log are the same run after run
        from hil.wire.bus import open_bus

        bus = open_bus(args.bus)
        print("LISTENING", flush=True)
        from hil.wire.links import read_signing_key
        from hil.wire.node import AUTOPILOT_ADDRESS, ENGINE_ADDRESS, PLANT_ADDRESS
        from hil.wire.scenario import load_scenario
        from plant_emulator.emulator import EmulatorOptions, PlantEmulator

        signing_key = None if args.signing_key is None else read_signing_key(args.signing_key, "plant-emulator")
        options = EmulatorOptions(
            mode=args.mode, speed=args.speed, mavlink_url=args.mavlink, bus=args.bus, open_bus=bus,
            can_profile=args.can_profile, out_dir=args.out, orders=args.orders, source=args.source,
            lockstep_timeout_s=args.lockstep_timeout, peer_timeout_s=args.peer_timeout,
            progress_every_s=args.progress_every,
            plant_address=PLANT_ADDRESS if args.address is None else args.address,
            autopilot_address=AUTOPILOT_ADDRESS if args.autopilot_address is None else args.autopilot_address,
            engine_address=ENGINE_ADDRESS if args.engine_address is None else args.engine_address,
            device_addresses=dict(args.device_address),
            can_rates=dict(args.can_rate),
            profile_costs=args.profile_costs, fault_crash_at_s=args.fault_crash_at,
            spin_polls=args.spin_polls, rehearse_s=rehearsal_lead(args), wait_peer=not args.no_wait_peer,
            checkpoint=args.checkpoint or args.resume, resume=args.resume, signing_key=signing_key,
            **ms_option("rt_spin_s", args.rt_spin_ms))
        cpu_limit = apply_realtime_tuning("plant-emulator", args)
        scenario = load_scenario(args.scenario)
        if args.duration is not None:
            scenario = dataclasses.replace(scenario, duration_s=args.duration)
        if args.faults is not None:
            scenario = with_faults_file(scenario, args.faults)
        emulator = PlantEmulator(scenario, options)
        emulator.open()
        return emulator.run()
    except UserError as exc:
        print(f"plant-emulator: error: {exc}", file=sys.stderr)
        return 2
    except _Stopped as why:
        print(f"plant-emulator: stopped by {why}; partial results written", file=sys.stderr)
        if emulator is not None and hasattr(emulator, "profile"):
            try:
                emulator.finish(len(emulator.rows))
            except Exception:
                pass
        return 143
    finally:
        if emulator is not None and hasattr(emulator, "bus"):
            emulator.close()
        elif bus is not None:  # stopped before its node took the bus over
            bus.shutdown()
        if cpu_limit is not None:
            cpu_limit.release()


if __name__ == "__main__":
    sys.exit(main())
