"""Campaign throughput: in-process runs of the seed route per minute through `hil.bench.campaign` on an
embedded LocalCluster with 1 and with 2 worker processes, in one run, and the speed-up; beside it the same
runs in plain processes without dask (a ProcessPoolExecutor), which is what the machine itself gives.

    .venv/bin/python -m benchmarks campaign

The campaign is the seed route (scenarios/seed_route.toml, to its last waypoint, about 1250 s simulated)
with a random current and wind per run, N = 24 runs (BENCH_CAMPAIGN_RUNS overrides), measured
BENCH_CAMPAIGN_REPEATS times (default 2), the configurations interleaved within each repeat so that a
change in the machine's load falls on all of them. Each cluster or pool is warmed (modules imported)
before the clock starts; the timed part of a dask row is `run_campaign` without the report: validation,
dispatch, the runs, results.parquet and summary.json. Columns: runs per minute; the mean loop time of
one run (the closed loop itself) and the mean CPU time of the run's thread (wall minus CPU: time the run
waited for a core or the GIL); the per-run overhead inside the worker (building the scenario, metrics,
the track: run wall time minus loop time); and the per-run engine overhead (wall time x workers minus
the runs' own wall times, over N: dispatch, result transfer, the parquet writes, idle workers at the
tail). Goal: speed-up >= 1.8 on 2 cores.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import pathlib
import platform
import statistics
import tempfile
import time

import pyarrow.parquet as pq

ROOT = pathlib.Path(__file__).resolve().parents[1]
CAMPAIGN = """
[campaign]
name = "bench_campaign"
scenario = "{scenario}"
runs = {runs}
seed = 1

[vary]
"environment.current_speed_mps" = {{ uniform = [0.0, 1.0] }}
"environment.current_set_deg" = {{ uniform = [0.0, 360.0] }}
"environment.wind_speed_mps" = {{ uniform = [0.0, 15.0] }}
"environment.wind_from_deg" = {{ uniform = [0.0, 360.0] }}
"""


def _warm() -> bool:
    import hil.bench.campaign  # noqa: F401
    import hil.bench.closed_loop  # noqa: F401
    import plant_emulator.simulator  # noqa: F401

    return True


def _row(engine: str, workers: int, rows: list[dict], start: float, wall: float) -> dict:
    n = len(rows)
    loop = sum(r["loop_time_s"] or 0.0 for r in rows) / n
    run_wall = sum(r["wall_time_s"] for r in rows)
    return {"engine": engine, "workers": workers, "runs": n, "failed": sum(r["status"] != "ok" for r in rows),
            "start_s": start, "wall_s": wall, "runs_per_min": 60.0 * n / wall, "loop_s": loop,
            "cpu_s": sum(r["cpu_time_s"] for r in rows) / n, "worker_overhead_s": run_wall / n - loop,
            "engine_overhead_s": (wall * workers - run_wall) / n}


def measure_dask(workers: int, campaign, out: pathlib.Path) -> dict:
    from hil.bench.campaign import _client, run_campaign

    t0 = time.perf_counter()
    client, cluster = _client(workers, None)
    client.run(_warm)
    start = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        run_campaign(campaign, out, client=client, progress=False, report=False)
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    return _row("dask", workers, pq.read_table(out / "results.parquet").to_pylist(), start, wall)


def measure_plain(workers: int, campaign) -> dict:
    """The same runs (`execute_run` on the same specs) in `workers` plain processes, no dask: the
    machine's own scaling, the ceiling of the dask rows."""
    from hil.bench.campaign import execute_run, run_specs, validate_campaign

    t0 = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_warm) as pool:
        list(pool.map(_warm_task, range(workers)))
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        specs = run_specs(campaign)
        validate_campaign(campaign, specs)
        rows = list(pool.map(execute_run, specs))
        wall = time.perf_counter() - t0
    return _row("plain", workers, rows, start, wall)


def _warm_task(_) -> bool:
    time.sleep(0.2)  # each pool process takes one: all are up before the clock starts
    return _warm()


def main() -> None:
    from hil.bench.campaign import load_campaign

    runs = int(os.environ.get("BENCH_CAMPAIGN_RUNS", "24"))
    repeats = int(os.environ.get("BENCH_CAMPAIGN_REPEATS", "2"))
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        tmp = pathlib.Path(tmp)
        path = tmp / "campaign.toml"
        path.write_text(CAMPAIGN.format(scenario=ROOT / "scenarios" / "seed_route.toml", runs=runs))
        campaign = load_campaign(path)
        for rep in range(repeats):
            for k in (1, 2):
                results.append({"repeat": rep + 1, **measure_dask(k, campaign, tmp / f"r{rep}w{k}")})
            for k in (1, 2):
                results.append({"repeat": rep + 1, **measure_plain(k, campaign)})
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} at the end")
    print("| repeat | engine | workers | runs | failed | start s | wall s | runs/min | loop s per run "
          "| CPU s per run | worker overhead s per run | engine overhead s per run |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['repeat']} | {r['engine']} | {r['workers']} | {r['runs']} | {r['failed']} | {r['start_s']:.1f} "
              f"| {r['wall_s']:.1f} | {r['runs_per_min']:.1f} | {r['loop_s']:.2f} | {r['cpu_s']:.2f} "
              f"| {r['worker_overhead_s']:.3f} | {r['engine_overhead_s']:.3f} |")
    for engine in ("dask", "plain"):
        ups = []
        for rep in range(1, repeats + 1):
            one, two = (next(r for r in results if (r["repeat"], r["engine"], r["workers"]) == (rep, engine, k))
                        for k in (1, 2))
            ups.append(two["runs_per_min"] / one["runs_per_min"])
        print(f"speed-up 2 workers / 1 worker, {engine}: " + ", ".join(f"{u:.2f}x" for u in ups)
              + f" (median {statistics.median(ups):.2f}x{'; goal >= 1.8x' if engine == 'dask' else ''})")


if __name__ == "__main__":
    main()
