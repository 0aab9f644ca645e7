"""`hil campaign CAMPAIGN.toml`: a campaign of closed-loop runs (Monte Carlo draws from `[vary]`, crossed
with a `[sweep]` grid) of one base scenario on dask.distributed: an embedded LocalCluster with one worker
process per core (`--workers K`), or an existing cluster (`--scheduler tcp://HOST:PORT`). Writes
results.parquet (one row per run), summary.json and report.md into `--out`; `--resume` skips the runs
already there. The file format and the columns: docs/campaigns.md.
"""

import argparse
import json
import pathlib
import sys

from hil.wire.errors import UserError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo runs and parameter sweeps of a scenario on dask",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("campaign", help="campaign TOML file (see campaigns/)")
    p.add_argument("--runs", type=_positive_int, default=None, metavar="N",
                   help="runs per sweep point, overriding [campaign] runs")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=_positive_int, default=None, metavar="K",
                        help="worker processes of the embedded LocalCluster (default: one per core)")
    engine.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on an existing dask cluster (dask scheduler + dask worker)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default out/campaigns/<name>)")
    p.add_argument("--resume", action="store_true", help="skip the run ids already in DIR/results.parquet")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep each run's directory (DIR/runs/run-NNNNNN: scenario, states.csv, metrics, report)")
    p.set_defaults(func=campaign_command)


def campaign_command(args) -> int:
    from hil.bench.campaign import load_campaign, run_campaign, summary_table
    from hil.bench.outdir import check_out_dir

    campaign = load_campaign(args.campaign, runs=args.runs)
    if args.scheduler is not None and "://" not in args.scheduler:
        raise UserError(f"--scheduler expects an address such as tcp://127.0.0.1:8786, got {args.scheduler!r}")
    out = check_out_dir(pathlib.Path(args.out) if args.out else pathlib.Path("out") / "campaigns" / campaign.name)
    summary = run_campaign(campaign, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           keep_runs=args.keep_runs, progress=True)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"campaign {campaign.name}: {summary['runs']} runs, {summary['failed']} failed, success rate "
              f"{100 * (summary['success_rate'] or 0):.1f} %; results in {out}/")
        print(summary_table(summary))
        print(f"report: {summary['report']}")
    return 0
