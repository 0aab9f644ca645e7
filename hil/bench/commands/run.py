"""`hil run SCENARIO`: a closed-loop run of a scenario file.

`--in-process` wires the pure autopilot and plant pieces in one process as fast as the CPU allows
(`hil.bench.closed_loop`); otherwise the bench starts `plant-emulator` and `autopilot` as two OS processes
talking MAVLink and CAN (`hil.bench.runner`) in realtime, accelerated or lockstep mode. Both write the same
`states.csv` and `metrics.json` into `--out`.
"""

import argparse
import dataclasses
import json
import pathlib
import sys

from hil.wire.errors import UserError
from hil.wire.process import cpu_latency_arg, positive_arg, rt_priority_arg


duration_arg = positive_arg("a number of seconds")  # --duration: simulated seconds


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run a scenario closed loop (in-process or two processes on the wire)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    p.add_argument("--in-process", action="store_true", help="run autopilot and plant in this process, no wire")
    p.add_argument("--controller", choices=["smc", "pid", "ilos"], help="override the scenario's controller")
    p.add_argument("--duration", type=duration_arg, default=None, metavar="S",
                   help="stop after S simulated seconds, overriding the scenario's duration_s (a realtime run "
                        "of the seed route takes about 20 minutes; --duration 60 is a one-minute look)")
    p.add_argument("--mode", choices=["realtime", "accelerated", "lockstep"], default="lockstep",
                   help="clock mode of the two-process run (default lockstep)")
    p.add_argument("--speed", type=float, default=None, help="speed-up factor for --mode accelerated")
    p.add_argument("--bus", default=None, metavar="SPEC",
                   help="CAN bus of the two-process run, overriding the scenario's [wire] bus: socketcan:vcan0 "
                        "(a Linux bench), socketcan:can0, udp_multicast (default; stays on this host)")
    p.add_argument("--rt-priority", type=rt_priority_arg, default=None, metavar="N",
                   help="realtime/accelerated: run both programs SCHED_FIFO at priority N (1-99; 0 = normal), "
                        "overriding the scenario's [wire] rt_priority; needs root or CAP_SYS_NICE")
    p.add_argument("--rt-cpu-latency-us", type=cpu_latency_arg, default=None, metavar="US",
                   help="realtime/accelerated: both programs hold the CPU wake-up latency limit at US "
                        "(0: idle CPUs poll), overriding [wire] rt_cpu_latency_us; needs root")
    p.add_argument("--gcs", default=None, metavar="URL",
                   help="a ground station's MAVLink link for the autopilot of a two-process run (e.g. "
                        "udpout:127.0.0.1:14550 for MAVProxy or QGroundControl)")
    p.add_argument("--nmea0183", default=None, metavar="URL",
                   help="a chart plotter's NMEA 0183 for the autopilot of a two-process run (its leg steers NAV "
                        "mode): udpin:HOST:PORT listens for the plotter's UDP output (e.g. udpin:127.0.0.1:10110 "
                        "for OpenCPN on this host), tcp:HOST:PORT connects to its TCP server")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing for a two-process run: both programs get FILE (a passphrase; the key is "
                        "its SHA-256, as MAVProxy's `signing key PASSPHRASE`), so the HIL link is signed both "
                        "ways and so is the --gcs link; the ground station needs the same passphrase")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario name>)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.set_defaults(func=run_command)


def run_command(args) -> int:
    from hil.bench.outdir import check_out_dir
    from hil.wire.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.controller:
        scenario = scenario.with_controller(args.controller)
    if args.duration is not None:  # both programs and the in-process loop read the scenario's
        scenario = dataclasses.replace(scenario, duration_s=args.duration)
    out = check_out_dir(pathlib.Path(args.out) if args.out else pathlib.Path("out") / scenario.name)
    if args.speed is not None and args.mode != "accelerated":
        raise UserError(f"--speed {args.speed} given with --mode {args.mode}: --speed applies to --mode accelerated only")
    if args.speed is not None and not args.speed > 0:
        raise UserError(f"--speed must be a positive factor, got {args.speed}")
    for flag, value in (("--gcs", args.gcs), ("--nmea0183", args.nmea0183)):
        if value is not None and args.in_process:
            raise UserError(f"{flag} is for a two-process run: the in-process loop has no autopilot process to "
                            "connect to")
    if args.nmea0183 is not None:
        from autopilot.plotter import parse_plotter_url

        try:
            parse_plotter_url(args.nmea0183)
        except ValueError as exc:
            raise UserError(f"--nmea0183: {exc}") from None
    autopilot_args = (["--gcs", args.gcs] if args.gcs else []) + (["--nmea0183", args.nmea0183] if args.nmea0183 else [])
    child_args: dict = {"autopilot": autopilot_args} if autopilot_args else {}
    if args.signing_key is not None:
        if args.in_process:
            raise UserError("--signing-key is for a two-process run: the in-process loop has no MAVLink link to sign")
        from hil.wire.links import read_signing_key

        read_signing_key(args.signing_key, "hil run")  # a bad file fails here, before any program starts
        key_file = str(pathlib.Path(args.signing_key).resolve())
        for program in ("autopilot", "plant-emulator"):
            child_args.setdefault(program, []).extend(["--signing-key", key_file])
    if args.bus is not None:
        if args.in_process:
            raise UserError("--bus applies to the two-process run, not to --in-process (which has no wire)")
        scenario = dataclasses.replace(scenario, wire={**scenario.wire, "bus": args.bus})
    tuning = {key: value for key, value in (("rt_priority", args.rt_priority),
                                            ("rt_cpu_latency_us", args.rt_cpu_latency_us)) if value is not None}
    if tuning:
        if args.in_process or args.mode == "lockstep":
            flag = "--" + next(iter(tuning)).replace("_", "-")
            raise UserError(f"{flag} applies to --mode realtime or accelerated (lockstep sets its own pace, "
                            "and --in-process has no programs)")
        scenario = dataclasses.replace(scenario, wire={**scenario.wire, **tuning})
    if args.in_process:
        from hil.bench.closed_loop import run_in_process_to_dir

        from hil.bench.report import build_report, run_info_from_scenario_file, write_manifest

        metrics = run_in_process_to_dir(scenario, out)
        info = run_info_from_scenario_file(args.scenario, mode="in-process")
        write_manifest(out, info)
        metrics["report"] = str(build_report(out, info, metrics))
    else:
        from hil.bench.runner import run_over_wire

        metrics = run_over_wire(scenario, pathlib.Path(args.scenario), mode=args.mode,
                                speed=args.speed or (1.0 if args.mode != "accelerated" else 10.0),
                                out_dir=out, progress=not args.json and sys.stderr.isatty(),
                                child_args=child_args or None)
    if args.json:
        from hil.wire.records import json_safe

        print(json.dumps(json_safe(metrics), indent=2))
        # where the files went, on stderr: stdout stays one JSON object for a pipe
        print(f"hil run: results in {out}/" + (f", report {metrics['report']}" if metrics.get("report") else ""),
              file=sys.stderr)
    else:
        def num(key, digits):
            value = metrics.get(key)
            return "n/a" if value is None else f"{value:.{digits}f}"

        print(f"{scenario.name} ({scenario.controller}): reached={metrics.get('reached')} "
              f"turn overshoot={num('max_turn_overshoot_m', 1)} m RMS XTE settled={num('rms_xte_settled_m', 2)} m "
              f"rudder reversals={num('rudder_reversals_per_min', 2)}/min; results in {out}/")
        if metrics.get("report"):
            print(f"report: {metrics['report']}")
    return 0
