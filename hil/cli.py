"""The `hil` console script: one argparse front door, one module per subcommand in `hil.bench.commands`.

Each command module exposes ``add_parser(subparsers)`` (registers its sub-parser and sets
``func``). A `UserError` from any command is printed as ``hil: error: ...`` with exit status 2 and no
traceback; an interrupted run exits 130.
"""

import argparse
import importlib
import sys

from hil.wire.errors import UserError

# subcommand name -> module in hil.bench.commands (imported lazily so `hil --help` stays fast)
COMMANDS = {
    "maneuver": "hil.bench.commands.maneuver",
    "run": "hil.bench.commands.run",
    "report": "hil.bench.commands.report",
    "autopilot-config": "hil.bench.commands.autopilot_config",
    "replay": "hil.bench.commands.replay",
    "campaign": "hil.bench.commands.campaign",
    "faults": "hil.bench.commands.faults",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hil", description="shiphil bench: manoeuvres, closed-loop runs, reports")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, module in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:  # a command still being built: keep the others usable
            if exc.name != module:
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except UserError as exc:
        print(f"hil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
