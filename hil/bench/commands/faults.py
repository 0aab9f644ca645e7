"""`hil faults [MATRIX.toml] [--out DIR] [--json]`: the fault matrix (`hil.bench.fault_matrix`): one
two-process run of the matrix's base scenario per row, each with its faults, judged against what the
row expects; prints a summary and the table and writes DIR/faults.md and DIR/faults.json (the table's
rows as JSON; --json prints it). The default matrix is faults/seed_matrix.toml, every fault kind on the
seed route. Rows run in parallel, one per core. The file format and the columns: docs/faults.md,
"The fault matrix". Exit status 1 when a row fails.
"""

import argparse
import json
import pathlib


def add_parser(sub) -> None:
    p = sub.add_parser("faults", help="run the fault matrix: every fault kind on a scenario, one verdict each",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("matrix", nargs="?", default=None,
                   help="matrix TOML file (default: faults/seed_matrix.toml)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default out/faults/<name>)")
    p.add_argument("--json", action="store_true", help="print DIR/faults.json instead of the table")
    p.set_defaults(func=faults_command)


def faults_command(args) -> int:
    from hil.bench.fault_matrix import DEFAULT_MATRIX, faults_table, load_matrix, run_matrix, summary
    from hil.bench.outdir import check_out_dir

    matrix = load_matrix(args.matrix or DEFAULT_MATRIX)
    out = check_out_dir(pathlib.Path(args.out) if args.out else pathlib.Path("out") / "faults" / matrix.name)
    results = run_matrix(matrix, out, progress=not args.json)
    result = summary(matrix, results)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"fault matrix {matrix.name}: {result['rows']} rows, {result['passed']} passed, "
              f"{result['failed']} failed; runs in {out}/")
        print(faults_table(results))
        print(f"table: {out / 'faults.md'}")
    return 0 if result["failed"] == 0 else 1
