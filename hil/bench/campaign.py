"""Campaigns (`hil campaign CAMPAIGN.toml`): many closed-loop runs of one base scenario, each with its own
values of chosen scenario fields (Monte Carlo draws from `[vary]`, crossed with a `[sweep]` grid), run on
dask.distributed and gathered into one table.

This module owns the campaign file (`load_campaign`), the run plan (`run_specs`: run ids, the per-run seeds
derived from the master seed and the run id through numpy's SeedSequence, the varied values), validation
before anything runs (`validate_campaign`: every run's scenario is built through the scenario schema), one
run on a worker (`execute_run`: never raises, a failure is an error row), the engine (`run_campaign`: an
embedded LocalCluster or an existing scheduler), the results (`results.parquet` written incrementally,
`summary.json`) and the campaign report (`report.md` with its plots). The file format, the engine, the
columns and the determinism rules are documented in docs/campaigns.md.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import itertools
import json
import math
import os
import pathlib
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

import numpy as np

from hil.wire.errors import ConfigError, UserError
from hil.wire.scenario import read_toml, scenario_from_dict

CAMPAIGN_MODES = ("in-process", "lockstep")
DISTRIBUTIONS = ("uniform", "normal", "choice")
RESULTS = "results.parquet"
PARTS = "results.parts"        # row batches written while the campaign runs, merged into RESULTS
SUMMARY = "summary.json"
REPORT = "report.md"
TRACK_EVERY_S = 10.0           # the track each run returns: one point per this much simulated time
SUCCESS_XTE_LPP = 0.5          # success: reached the last waypoint and max_abs_xte_tracking_m within this many Lpp
# the columns that measure the machine, not the ship: they differ from run to run of the same file and
# are left out of every determinism comparison (docs/campaigns.md)
TIMING_COLUMNS = ("wall_time_s", "cpu_time_s", "loop_time_s")
LEADING_COLUMNS = ("run_id", "seed", "controller", "status", "error", "success")
TRACK_COLUMNS = ("track_t_s", "track_north_m", "track_east_m", "track_heading_deg")
# the turn and settled metrics summary.json gives percentiles of, per controller
SUMMARY_METRICS = ("max_turn_overshoot_m", "max_abs_xte_after_turn_m", "rms_xte_settled_m", "max_abs_xte_settled_m")
TRACKING = "max_abs_xte_tracking_m"
PLOT_METRICS = SUMMARY_METRICS + (TRACKING,)
# the embedded cluster's workers: no statistical profiler. dask's worker samples the stack of every
# thread 100 times a second for the dashboard's profile page (on by default); a campaign's cluster has
# no dashboard, and the sampling takes the GIL from the run and a core from the other workers (0.8 % of
# a core per worker, docs/campaigns.md "Throughput")
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
FLUSH_EVERY_S = 1.0            # a finished run reaches the disk within about this long
WORKER_WAIT_S = 60.0           # an existing scheduler must have a worker within this long


# ---------------------------------------------------------------- the campaign file

@dataclass(frozen=True)
class Distribution:
    """One `[vary]` entry: uniform = [lo, hi]; normal = [mean, sd] with optional min/max (a normal
    truncated to [min, max], drawn by scipy's truncnorm); choice = [v1, v2, ...] (equally likely)."""

    path: str
    kind: str
    params: tuple
    min: float | None = None
    max: float | None = None

    def sample(self, rng: np.random.Generator):
        if self.kind == "uniform":
            return float(rng.uniform(self.params[0], self.params[1]))
        if self.kind == "choice":
            return self.params[int(rng.integers(len(self.params)))]
        mean, sd = self.params
        if sd == 0:
            return float(mean)
        if self.min is None and self.max is None:
            return float(rng.normal(mean, sd))
        from scipy.stats import truncnorm

        a = -math.inf if self.min is None else (self.min - mean) / sd
        b = math.inf if self.max is None else (self.max - mean) / sd
        return float(truncnorm.rvs(a, b, loc=mean, scale=sd, random_state=rng))

    def bounds(self) -> list:
        """The values at the ends of the support (checked against the field's range before anything
        runs, so a range the draws reach only now and then is refused all the same)."""
        if self.kind == "uniform":
            return [float(self.params[0]), float(self.params[1])]
        if self.kind == "choice":
            return list(self.params)
        return [float(v) for v in (self.min, self.max) if v is not None]


@dataclass(frozen=True)
class Campaign:
    path: str
    name: str
    scenario_path: str     # the base scenario, resolved
    base: dict             # its parsed TOML
    runs: int              # runs per grid point
    seed: int              # master seed
    mode: str
    vary: tuple            # Distribution, in file order
    sweep: tuple           # (path, values), in file order
    timeout_s: float | None = None

    @property
    def grid(self) -> list[dict]:
        paths = [p for p, _ in self.sweep]
        return [dict(zip(paths, combo)) for combo in itertools.product(*(v for _, v in self.sweep))]

    @property
    def total_runs(self) -> int:
        return self.runs * len(self.grid)

    @property
    def value_columns(self) -> list[str]:
        return [p for p, _ in self.sweep] + [d.path for d in self.vary]

    @property
    def digest(self) -> str:
        """What the results depend on, apart from the run count: a resumed campaign must match it."""
        plan = {"seed": self.seed, "mode": self.mode, "base": self.base, "scenario": self.scenario_path,
                "vary": [(d.path, d.kind, list(d.params), d.min, d.max) for d in self.vary],
                "sweep": [(p, list(v)) for p, v in self.sweep], "timeout_s": self.timeout_s}
        return hashlib.sha256(json.dumps(plan, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _uniform_list(source, key, values) -> tuple:
    """A non-empty list of values of one kind (numbers, strings or booleans); numbers given partly as
    floats become floats, so the results column has one type."""
    if not isinstance(values, list) or not values:
        raise ConfigError(source, key, f"expected a non-empty list of values, got {values!r}")
    kinds = {"number" if _number(v) else type(v).__name__ for v in values}
    if len(kinds) != 1 or not kinds <= {"number", "str", "bool"}:
        raise ConfigError(source, key, f"expected values of one kind (numbers, strings or true/false), got {values!r}")
    if kinds == {"number"} and any(isinstance(v, float) for v in values):
        values = [float(v) for v in values]
    return tuple(values)


def _distribution(source, path: str, spec) -> Distribution:
    key = f"vary.{path}"
    if not isinstance(spec, dict):
        raise ConfigError(source, key, f"expected an inline table such as {{ uniform = [0.0, 1.0] }}, got {spec!r}")
    kinds = [k for k in DISTRIBUTIONS if k in spec]
    if len(kinds) != 1:
        raise ConfigError(source, key, f"expected exactly one distribution of {', '.join(DISTRIBUTIONS)}")
    kind = kinds[0]
    allowed = {kind} | ({"min", "max"} if kind == "normal" else set())
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ConfigError(source, f"{key}.{unknown[0]}", f"unknown key for a {kind} distribution (expected {', '.join(sorted(allowed))})")
    raw = spec[kind]
    if kind == "choice":
        return Distribution(path, kind, _uniform_list(source, f"{key}.choice", raw))
    if not (isinstance(raw, list) and len(raw) == 2 and all(_number(v) for v in raw)):
        what = "[lo, hi]" if kind == "uniform" else "[mean, sd]"
        raise ConfigError(source, f"{key}.{kind}", f"expected {what} (two finite numbers), got {raw!r}")
    a, b = float(raw[0]), float(raw[1])
    if kind == "uniform":
        if not a <= b:
            raise ConfigError(source, f"{key}.uniform", f"expected lo <= hi, got [{a}, {b}]")
        return Distribution(path, kind, (a, b))
    if b < 0:
        raise ConfigError(source, f"{key}.normal", f"expected a standard deviation >= 0, got {b}")
    lim = {}
    for name in ("min", "max"):
        if name in spec:
            if not _number(spec[name]):
                raise ConfigError(source, f"{key}.{name}", f"expected a finite number, got {spec[name]!r}")
            lim[name] = float(spec[name])
    if "min" in lim and "max" in lim and not lim["min"] < lim["max"]:
        raise ConfigError(source, f"{key}.max", f"expected max > min, got min {lim['min']}, max {lim['max']}")
    for name, value in lim.items():
        if b == 0 and value != a and (value > a if name == "min" else value < a):
            raise ConfigError(source, f"{key}.{name}", f"excludes the mean {a} of a normal with sd 0")
    return Distribution(path, kind, (a, b), lim.get("min"), lim.get("max"))


def load_campaign(path, runs: int | None = None) -> Campaign:
    """Read and check a campaign file (its format: the module doc and docs/campaigns.md). `runs`
    overrides `[campaign] runs`. Field values are checked against the scenario by `validate_campaign`."""
    path = pathlib.Path(path)
    data = read_toml(path)
    unknown = sorted(set(data) - {"campaign", "vary", "sweep"})
    if unknown:
        raise ConfigError(path, unknown[0], "unknown table (expected campaign, vary, sweep)")
    cp = data.get("campaign")
    if not isinstance(cp, dict):
        raise ConfigError(path, "campaign", "missing (required): a [campaign] table with name and scenario")
    known = {"name", "scenario", "runs", "seed", "mode", "timeout_s"}
    unknown = sorted(set(cp) - known)
    if unknown:
        raise ConfigError(path, f"campaign.{unknown[0]}", f"unknown field (expected one of: {', '.join(sorted(known))})")
    name = cp.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(path, "campaign.name", f"expected a non-empty name without '/', got {name!r}")
    scen = cp.get("scenario")
    if not isinstance(scen, str) or not scen:
        raise ConfigError(path, "campaign.scenario", "missing (required): the base scenario file, relative to this file")
    scenario_path = (path.parent / scen).resolve()
    if not scenario_path.is_file():
        raise ConfigError(path, "campaign.scenario", f"scenario file {scenario_path} does not exist")
    base = read_toml(scenario_path)
    count = cp.get("runs", 1) if runs is None else runs
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        where = "--runs" if runs is not None else "campaign.runs"
        raise ConfigError(path, where, f"expected a whole number of runs >= 1, got {count!r}")
    seed = cp.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(path, "campaign.seed", f"expected a non-negative integer, got {seed!r}")
    mode = cp.get("mode", "in-process")
    if mode not in CAMPAIGN_MODES:
        raise ConfigError(path, "campaign.mode", f"expected one of {', '.join(CAMPAIGN_MODES)}, got {mode!r}")
    timeout = cp.get("timeout_s")
    if timeout is not None and not (_number(timeout) and timeout > 0):
        raise ConfigError(path, "campaign.timeout_s", f"expected a positive number of seconds, got {timeout!r}")

    vary_t = data.get("vary", {})
    sweep_t = data.get("sweep", {})
    for key, table in (("vary", vary_t), ("sweep", sweep_t)):
        if not isinstance(table, dict):
            raise ConfigError(path, key, "expected a table of \"dotted.path\" = ... entries")
    vary = tuple(_distribution(path, p, spec) for p, spec in vary_t.items())
    sweep = tuple((p, _uniform_list(path, f"sweep.{p}", v)) for p, v in sweep_t.items())
    both = sorted(set(vary_t) & set(sweep_t))
    if both:
        raise ConfigError(path, f"sweep.{both[0]}", "also in [vary]: a field is either drawn or swept, not both")
    for p in list(vary_t) + list(sweep_t):
        parts = p.split(".")
        if not all(parts):
            raise ConfigError(path, p, "expected a dotted scenario path such as environment.current_speed_mps")
    return Campaign(path=str(path), name=name, scenario_path=str(scenario_path), base=base, runs=count, seed=seed,
                    mode=mode, vary=vary, sweep=sweep, timeout_s=float(timeout) if timeout is not None else None)


# ---------------------------------------------------------------- the run plan

@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs for one run (picklable; the base scenario travels with it)."""

    run_id: int
    seed: int
    values: dict           # dotted path -> value: the sweep point, the draws, and the seeds the run sets
    base: dict
    scenario_path: str
    mode: str
    campaign: str
    keep_dir: str | None = None
    timeout_s: float | None = None
    derived: tuple = ()    # the paths in `values` the campaign set itself (the seeds), not the file

    def row_values(self) -> dict:
        """The values as results columns: the file's paths; the sensor seed is the row's `seed`, a
        wave seed is `wave_seed`."""
        row = {p: v for p, v in self.values.items() if p not in self.derived}
        if "environment.waves.seed" in self.derived:
            row["wave_seed"] = self.values["environment.waves.seed"]
        return row


def run_seeds(master: int, run_id: int) -> tuple[np.random.Generator, int, int]:
    """Run `run_id`'s randomness, from (master seed, run id) alone: SeedSequence(master,
    spawn_key=(run_id,)) is the run's sequence (the run_id-th child of SeedSequence(master)); its three
    children give the generator of the [vary] draws, the sensor seed (the row's `seed`) and the wave
    seed. No completion order or worker count enters."""
    children = np.random.SeedSequence(master, spawn_key=(run_id,)).spawn(3)
    return (np.random.default_rng(children[0]), int(children[1].generate_state(1)[0]),
            int(children[2].generate_state(1)[0]))


def run_specs(campaign: Campaign, keep_root=None) -> list[RunSpec]:
    """Every run of the campaign, by run id. Run ids go replicate-major (run id = replicate x grid size
    + grid index), so a larger `--runs` keeps the ids, values and seeds of the smaller campaign."""
    grid = campaign.grid
    specs = []
    for run_id in range(campaign.total_runs):
        rng, sensor_seed, wave_seed = run_seeds(campaign.seed, run_id)
        values = dict(grid[run_id % len(grid)])
        for dist in campaign.vary:
            values[dist.path] = dist.sample(rng)
        derived = []
        if "sensors.seed" not in values:
            values["sensors.seed"] = sensor_seed
            derived.append("sensors.seed")
        env = campaign.base.get("environment")
        if isinstance(env, dict) and isinstance(env.get("waves"), dict) and "environment.waves.seed" not in values:
            values["environment.waves.seed"] = wave_seed
            derived.append("environment.waves.seed")
        keep = str(pathlib.Path(keep_root) / f"run-{run_id:06d}") if keep_root is not None else None
        specs.append(RunSpec(run_id=run_id, seed=int(values["sensors.seed"]), values=values, base=campaign.base,
                             scenario_path=campaign.scenario_path, mode=campaign.mode, campaign=campaign.name,
                             keep_dir=keep, timeout_s=campaign.timeout_s, derived=tuple(derived)))
    return specs


def apply_values(base: dict, values: dict, source) -> dict:
    """The base scenario's dict with each dotted path set (missing tables are created)."""
    data = copy.deepcopy(base)
    for path, value in values.items():
        node = data
        parts = path.split(".")
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(source, path, f"{'.'.join(parts[:i + 1])} is a value, not a table")
            node = nxt
        node[parts[-1]] = value
    return data


def build_scenario(spec_base: dict, values: dict, scenario_path: str, mode: str):
    """One run's Scenario through the scenario schema, and the checks the programs make of what the
    schema keeps as plain tables (gain names, [sensors], [wire]), each a ConfigError naming the field."""
    from autopilot.config import all_gains
    from plant_emulator.sensors import sensor_config

    data = apply_values(spec_base, values, scenario_path)
    scenario = scenario_from_dict(data, scenario_path)
    all_gains(scenario.gains, scenario_path)
    sensor_config(scenario.sensors, scenario.dt_s, scenario.control_period_s, scenario_path,
                  mode="lockstep" if mode == "lockstep" else None)
    if mode == "lockstep":
        from hil.bench.runner import wire_config

        wire_config(scenario.wire, scenario_path)
    return data, scenario


def validate_campaign(campaign: Campaign, specs: list[RunSpec]) -> None:
    """Refuse the campaign before anything runs: the ends of every distribution's support and every
    run's scenario are built through the scenario schema; the error names the campaign path."""
    def check(values: dict, what: str, path: str | None):
        try:
            build_scenario(campaign.base, values, campaign.scenario_path, campaign.mode)
        except ConfigError as exc:
            named = path or next((p for p in values if exc.key == p or exc.key.startswith(p + ".")), None)
            where = f"[{'sweep' if any(p == named for p, _ in campaign.sweep) else 'vary'}] {named}" if named else "the base scenario"
            raise ConfigError(campaign.path, named or "campaign.scenario",
                              f"{what} is refused by the scenario ({where}): {exc}") from None

    defaults = {p: v[0] for p, v in campaign.sweep}
    for dist in campaign.vary:
        for value in dist.bounds():
            check({**defaults, dist.path: value}, f"{dist.kind} value {value!r}", dist.path)
    for path, values in campaign.sweep:
        for value in values:
            check({**defaults, path: value}, f"sweep value {value!r}", path)
    for spec in specs:
        check(spec.values, f"run {spec.run_id}", None)


# ---------------------------------------------------------------- one run (on a worker)

def _clean_float(value):
    """Metrics as column values: bools stay, numbers become floats, NaN/inf become null."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.floating, np.integer)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def _track(rows, period_s: float) -> dict:
    every = max(1, round(TRACK_EVERY_S / period_s))
    picked = rows[::every]
    if rows and picked[-1] is not rows[-1]:
        picked = picked + [rows[-1]]
    return {"track_t_s": [float(r["t_s"]) for r in picked], "track_north_m": [float(r["north_m"]) for r in picked],
            "track_east_m": [float(r["east_m"]) for r in picked],
            "track_heading_deg": [float(r["heading_deg"]) for r in picked]}


def _run(spec: RunSpec, scenario, data: dict) -> tuple[list, dict, float]:
    """Run one scenario; (states rows, metrics, loop seconds)."""
    if spec.mode == "in-process":
        from hil.bench.closed_loop import run_in_process

        result = run_in_process(scenario)
        if spec.keep_dir:
            from hil.bench.report import build_report, run_info_from_scenario_file, write_manifest
            from hil.wire.records import write_metrics_json, write_states_csv

            out = pathlib.Path(spec.keep_dir)
            path = _write_scenario(out, data, scenario)
            write_states_csv(out / "states.csv", result.rows)
            write_metrics_json(out / "metrics.json", result.metrics)
            info = run_info_from_scenario_file(path, mode="in-process")
            write_manifest(out, info)
            build_report(out, info, result.metrics)
        return result.rows, result.metrics, result.wall_time_s
    from hil.bench.runner import run_over_wire
    from hil.wire.records import read_states_csv

    out = pathlib.Path(spec.keep_dir) if spec.keep_dir else pathlib.Path(tempfile.mkdtemp(prefix=f"hil-campaign-{spec.run_id}-"))
    try:
        path = _write_scenario(out, data, scenario)
        t0 = time.perf_counter()
        metrics = run_over_wire(scenario, path, mode="lockstep", out_dir=out, progress=False,
                                timeout_s=spec.timeout_s, report=spec.keep_dir is not None)
        loop = time.perf_counter() - t0
        rows = read_states_csv(out / "states.csv")
    finally:
        if not spec.keep_dir:
            shutil.rmtree(out, ignore_errors=True)
    metrics.pop("report", None)
    return rows, metrics, loop


def _write_scenario(out: pathlib.Path, data: dict, scenario) -> pathlib.Path:
    """The run's scenario as a file (the plant-emulator reads one; --keep-runs keeps it), with the
    references the base file made relative to itself made absolute."""
    import tomli_w

    data = copy.deepcopy(data)
    data.setdefault("ship", {})["name"] = scenario.ship if scenario.ship.endswith(".toml") else data["ship"]["name"]
    profile = data.get("wire", {}).get("can_profile")
    if isinstance(profile, str) and profile.endswith(".toml") and not pathlib.Path(profile).is_absolute():
        data["wire"]["can_profile"] = str((pathlib.Path(scenario.path).parent / profile).resolve())
    out.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.toml"
    path.write_text(f"# run of campaign scenario {scenario.path}\n" + tomli_w.dumps(data))
    return path


def tracking_xte(metrics: dict) -> float | None:
    """The largest |XTE| the ship itself made: over leg 1 (it starts on the track), the turn overshoots
    and the |XTE| after each turn is complete. Unlike `max_abs_xte_m` it leaves out the offset at a
    wheel-over switch, which is the route's geometry (about 300 m on the seed route), not an error."""
    legs = metrics.get("legs") or []
    parts = [legs[0].get("max_abs_xte_m")] if legs else []
    parts += [metrics.get("max_turn_overshoot_m"), metrics.get("max_abs_xte_after_turn_m")]
    parts = [float(v) for v in parts if v is not None and math.isfinite(v)]
    return max(parts) if parts else None


def execute_run(spec: RunSpec) -> dict:
    """One run, as its results row. Never raises: a run that fails (raises, times out, diverges) is a
    row with status "error" and the error text, so it never stops the campaign."""
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    row = {"run_id": spec.run_id, "seed": spec.seed, **spec.row_values(), "controller": None, "status": "ok",
           "error": "", "success": False}
    try:
        data, scenario = build_scenario(spec.base, spec.values, spec.scenario_path, spec.mode)
        row["controller"] = scenario.controller
        rows, metrics, loop = _run(spec, scenario, data)
        north = np.array([r["north_m"] for r in rows], float)
        east = np.array([r["east_m"] for r in rows], float)
        if not (np.all(np.isfinite(north)) and np.all(np.isfinite(east))):
            bad = int(np.argmax(~(np.isfinite(north) & np.isfinite(east))))
            raise ArithmeticError(f"diverged: non-finite position at t = {rows[bad]['t_s']:.1f} s")
        for key, value in metrics.items():
            if key not in row and (value is None or isinstance(value, (bool, int, float, str, np.floating))):
                row[key] = _clean_float(value)
        row[TRACKING] = tracking_xte(metrics)
        lpp = float(metrics["lpp_m"])
        row["success"] = bool(metrics["reached"]) and row[TRACKING] is not None and row[TRACKING] <= SUCCESS_XTE_LPP * lpp
        row.update(_track(rows, scenario.control_period_s))
        row["loop_time_s"] = float(loop)
    except Exception as exc:  # every failure is a row: the campaign goes on
        row.update(status="error", error=f"{type(exc).__name__}: {exc}", success=False)
    row["wall_time_s"] = time.perf_counter() - wall0
    # the CPU this thread spent on the run: below wall_time_s by the time it waited (for a core, for the
    # GIL) or, in lockstep, left to the two programs
    row["cpu_time_s"] = time.thread_time() - cpu0
    return row


# ---------------------------------------------------------------- results on disk

class ResultsStore:
    """`results.parquet` kept up to date while the campaign runs: finished rows go to small part files
    in `results.parts/` (each written whole, then renamed: a killed campaign leaves only whole parts),
    merged into `results.parquet` (sorted by run id) at the end, on an interrupt, and by `--resume`."""

    def __init__(self, out: pathlib.Path, campaign: Campaign):
        self.out, self.campaign = out, campaign
        self.path, self.parts = out / RESULTS, out / PARTS
        self.buffer: list[dict] = []
        self.last_flush = time.monotonic()
        self.count = 0

    def clear(self) -> None:
        shutil.rmtree(self.parts, ignore_errors=True)
        for name in (RESULTS, SUMMARY, REPORT):
            (self.out / name).unlink(missing_ok=True)

    def read(self):
        """Every row on disk (results.parquet and parts), one per run id, sorted; None if none."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = []
        if self.path.exists():
            table = pq.read_table(self.path)
            meta = table.schema.metadata or {}
            digest = meta.get(b"campaign_digest", b"").decode()
            if digest and digest != self.campaign.digest:
                raise UserError(f"{self.path} holds the results of a different campaign (its file, base scenario or "
                                f"seed changed); run without --resume to start afresh, or use another --out")
            tables.append(table.replace_schema_metadata(None))
        tables += [pq.read_table(p) for p in sorted(self.parts.glob("part-*.parquet"))] if self.parts.exists() else []
        if not tables:
            return None
        table = pa.concat_tables(tables, promote_options="permissive")
        ids = table.column("run_id").to_pylist()
        first = {}
        for i, rid in enumerate(ids):
            first.setdefault(rid, i)
        order = sorted(first, key=int)
        return table.take([first[r] for r in order])

    def done_ids(self) -> set[int]:
        table = self.read()
        return set() if table is None else set(table.column("run_id").to_pylist())

    def add(self, row: dict) -> None:
        self.buffer.append(row)
        self.count += 1
        if time.monotonic() - self.last_flush >= FLUSH_EVERY_S:
            self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.last_flush = time.monotonic()
        if not self.buffer:
            return
        self.parts.mkdir(parents=True, exist_ok=True)
        n = len(list(self.parts.glob("part-*.parquet")))
        path = self.parts / f"part-{n:06d}-{os.getpid()}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(pa.Table.from_pylist(self.buffer), tmp)
        os.replace(tmp, path)
        self.buffer = []

    def consolidate(self):
        """Merge everything into results.parquet (columns in a fixed order, rows by run id)."""
        import pyarrow.parquet as pq

        self.flush()
        table = self.read()
        if table is None:
            return None
        table = table.select(column_order(table.column_names, self.campaign))
        table = table.replace_schema_metadata({"campaign": self.campaign.name, "campaign_digest": self.campaign.digest})
        tmp = self.path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)
        shutil.rmtree(self.parts, ignore_errors=True)
        return table


def column_order(names, campaign: Campaign) -> list[str]:
    """run id, seed, the varied values, controller/status/error/success, the metrics by name, the track,
    then the timing columns: the same order whatever order the runs finished in."""
    names = list(names)
    first = [c for c in LEADING_COLUMNS[:2] + ("wave_seed",) if c in names]
    values = [c for c in campaign.value_columns if c in names]
    values += sorted(c for c in names if "." in c and c not in values)  # sensors.seed and the like
    lead = [c for c in LEADING_COLUMNS[2:] if c in names]
    tail = [c for c in TRACK_COLUMNS + TIMING_COLUMNS if c in names]
    metrics = sorted(c for c in names if c not in first + values + lead + tail)
    return first + values + lead + metrics + tail


# ---------------------------------------------------------------- the engine

class _Progress:
    """tqdm on a terminal; plain lines on stderr otherwise (every 10 % or 30 s)."""

    def __init__(self, total: int, label: str, enabled: bool, tty: bool | None = None):
        self.total, self.label, self.enabled = total, label, enabled
        self.done = self.errors = 0
        self.bar = None
        self.last_line, self.last_tenth = time.monotonic(), 0
        if enabled and (sys.stderr.isatty() if tty is None else tty):
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=label, unit="run", file=sys.stderr, dynamic_ncols=True)

    def update(self, row: dict) -> None:
        self.done += 1
        self.errors += row.get("status") != "ok"
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(errors=self.errors, refresh=False)
            return
        tenth = 10 * self.done // max(self.total, 1)  # whole tenths: no float steps skipping a line
        if tenth > self.last_tenth or time.monotonic() - self.last_line >= 30 or self.done == self.total:
            self.last_line, self.last_tenth = time.monotonic(), tenth
            print(f"{self.label}: {self.done}/{self.total} runs done, {self.errors} failed", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def dask_setup(worker) -> None:
    """The embedded cluster's worker preload (dask runs it as each worker process starts): the worker
    ignores SIGINT. Ctrl-C on a terminal reaches the whole foreground process group, the workers too;
    a worker that took it would die mid-run with a traceback of its own, and the client would see a
    lost worker. Ignoring it leaves the interrupt to the client, which keeps what finished and closes
    the cluster (docs/campaigns.md, "Interrupts and resume"). A cluster of its own (`--scheduler`) is
    left as its owner started it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _interrupt_held():
    """Hold a Ctrl-C that comes while the cluster starts until it has started, then raise it: the
    caller closes a started cluster as after any interrupt, where one stopped half-way through its start
    cannot be closed (dask's exit hook then fails on it with a traceback). Outside the main thread, where
    Python delivers no signal, a plain pass-through."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if held:
        raise KeyboardInterrupt


def _client(workers: int | None, scheduler: str | None):
    """A dask.distributed Client: on an existing scheduler, or on an embedded LocalCluster of worker
    processes (one thread each: a run is CPU-bound Python) bound to the loopback interface."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            client.close()
            raise UserError(f"no dask worker joined the scheduler at {scheduler} within {WORKER_WAIT_S:.0f} s "
                            "(start one: dask worker " + scheduler + ")") from None
        return client, None
    import warnings

    import dask

    # each nanny hands its worker processes (a respawned one too) the config of the moment it was made
    with warnings.catch_warnings(), dask.config.set(WORKER_CONFIG):
        # the scheduler's small HTTP server (health checks) tries :8787 first and takes another port
        # when a cluster already holds it; that is expected here, not worth a warning
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=logging.CRITICAL,
                               preload=[__name__])  # dask_setup below, in every worker (and a respawned one)
    return Client(cluster), cluster


def run_campaign(campaign: Campaign, out, *, workers: int | None = None, scheduler: str | None = None,
                 resume: bool = False, keep_runs: bool = False, progress: bool = True, report: bool = True,
                 client=None, stop_after: int | None = None) -> dict:
    """Validate, run every run not yet done, write results.parquet, summary.json and (unless
    `report=False`) report.md into `out`; return the summary. `client`: a dask Client to use (and leave
    open) instead of making one (the benchmark's warm workers). `stop_after` (tests) interrupts as
    Ctrl-C would once that many runs of this invocation have finished. An interrupt
    (KeyboardInterrupt) keeps what finished and re-raises."""
    from hil.bench.outdir import check_out_dir

    out = check_out_dir(out)
    specs = run_specs(campaign, keep_root=(out / "runs") if keep_runs else None)
    validate_campaign(campaign, specs)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultsStore(out, campaign)
    if resume:
        done = store.done_ids()
        store.consolidate()
    else:
        done = set()
        store.clear()
    todo = [s for s in specs if s.run_id not in done]
    label = f"campaign {campaign.name}"
    if progress and done:
        print(f"{label}: resuming, {len(done)} runs already in {store.path}, {len(todo)} to run", file=sys.stderr)
    interrupted = False
    if todo:
        from distributed import as_completed

        own = client is None
        cluster = None
        bar = _Progress(len(todo), label, progress)
        try:
            if own:
                with _interrupt_held():
                    client, cluster = _client(workers, scheduler)
            keys = [f"hil-campaign-{campaign.name}-{campaign.digest}-{s.run_id}" for s in todo]
            futures = client.map(execute_run, todo, key=keys, pure=False)
            by_key = {f.key: s for f, s in zip(futures, todo)}
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as exc:  # the task itself failed: a lost worker, a killed process
                    spec = by_key[future.key]
                    row = {"run_id": spec.run_id, "seed": spec.seed, **spec.row_values(), "status": "error",
                           "error": f"{type(exc).__name__}: {exc}", "success": False}
                future.release()
                store.add(row)
                bar.update(row)
                if stop_after is not None and store.count >= stop_after:
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            bar.close()
            try:
                store.consolidate()
            finally:
                if own and client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
                if interrupted and progress:
                    print(f"{label}: interrupted; {len(store.done_ids())} runs kept in {store.path} "
                          "(--resume continues)", file=sys.stderr)
    table = store.consolidate() if not todo else store.read()
    if table is None:
        raise UserError(f"{label}: no run finished")
    summary = summarize(table, campaign)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    if report:
        summary["report"] = str(write_campaign_report(out, table, campaign, summary))
    return summary


# ---------------------------------------------------------------- summary and report

def _percentiles(values) -> dict:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return {"p50": None, "p95": None, "p99": None, "max": None, "n": 0}
    p50, p95, p99 = np.percentile(v, [50, 95, 99])
    return {"p50": float(p50), "p95": float(p95), "p99": float(p99), "max": float(v.max()), "n": int(len(v))}


def summarize(table, campaign: Campaign) -> dict:
    """summary.json: runs, failures and success rate (reached, max_abs_xte_tracking_m within 0.5 Lpp; a run
    that failed counts as no success) overall and per controller, and p50/p95/p99/max of the turn and
    settled metrics per controller (over the runs that finished)."""
    cols = table.to_pydict()
    n = len(cols["run_id"])
    groups = {}
    for i in range(n):
        groups.setdefault(cols["controller"][i] or "(none)", []).append(i)

    def stats(idx):
        ok = [i for i in idx if cols["status"][i] == "ok"]
        succ = sum(bool(cols["success"][i]) for i in idx)
        out = {"runs": len(idx), "failed": len(idx) - len(ok), "successes": succ,
               "success_rate": succ / len(idx) if idx else None}
        out["metrics"] = {m: _percentiles([cols[m][i] for i in ok]) for m in SUMMARY_METRICS if m in cols}
        return out

    per = {k: stats(v) for k, v in sorted(groups.items())}
    whole = stats(list(range(n)))
    whole.pop("metrics")
    return {"campaign": campaign.name, "mode": campaign.mode, "seed": campaign.seed,
            "success_definition": f"reached the last waypoint and {TRACKING} <= {SUCCESS_XTE_LPP} Lpp",
            "runs_planned": campaign.total_runs, **whole, "per_controller": per}


def summary_table(summary: dict) -> str:
    """The per-controller Markdown table of a summary (report.md and docs/control.md)."""
    head = "| controller | runs | failed | success rate |"
    rule = "|---|---|---|---|"
    for m in SUMMARY_METRICS:
        head += f" {m} p50 / p95 / p99 / max |"
        rule += "---|"
    lines = [head, rule]
    for kind, s in summary["per_controller"].items():
        rate = "n/a" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %"
        line = f"| {kind} | {s['runs']} | {s['failed']} | {rate} |"
        for m in SUMMARY_METRICS:
            p = s["metrics"].get(m, {})
            line += " n/a |" if not p or p["p50"] is None else \
                f" {p['p50']:.1f} / {p['p95']:.1f} / {p['p99']:.1f} / {p['max']:.1f} |"
        lines.append(line)
    return "\n".join(lines)


def sweep_table(table, campaign: Campaign) -> str:
    """One Markdown row per sweep point: its values, runs, failures, success rate, and the median and
    maximum over its runs of max |XTE|, turn overshoot and settled max |XTE| (report.md, docs/control.md)."""
    cols = table.to_pydict()
    paths = [p for p, _ in campaign.sweep]
    groups = {}
    for i in range(len(cols["run_id"])):
        groups.setdefault(tuple(cols[p][i] for p in paths), []).append(i)
    metrics = (TRACKING, "max_turn_overshoot_m", "max_abs_xte_settled_m")
    lines = ["| " + " | ".join(paths) + " | runs | failed | success rate | "
             + " | ".join(f"{m} p50 / max" for m in metrics) + " |",
             "|" + "---|" * (len(paths) + 3 + len(metrics))]
    for point in sorted(groups, key=lambda k: [str(v) if isinstance(v, str) else v for v in k]):
        idx = groups[point]
        ok = [i for i in idx if cols["status"][i] == "ok"]
        succ = sum(bool(cols["success"][i]) for i in idx)
        cells = [f"{v:g}" if isinstance(v, float) else str(v) for v in point]
        cells += [str(len(idx)), str(len(idx) - len(ok)), f"{100 * succ / len(idx):.0f} %"]
        for m in metrics:
            p = _percentiles([cols[m][i] for i in ok]) if m in cols else {"p50": None}
            cells.append("n/a" if p["p50"] is None else f"{p['p50']:.2f} / {p['max']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _save(fig, ax, path, xlabel: str, ylabel: str, title: str) -> None:
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _safe_name(path: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in path)


def write_campaign_report(out: pathlib.Path, table, campaign: Campaign, summary: dict) -> pathlib.Path:
    """report.md and its plots: the CDF of settled max |XTE| per controller, each metric against each
    varied parameter, the envelope of all tracks over the planned route, the worst run's track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.bench.report import RunInfo, plot_track

    cols = table.to_pydict()
    n = len(cols["run_id"])
    ok = [i for i in range(n) if cols["status"][i] == "ok"]
    kinds = sorted({cols["controller"][i] or "(none)" for i in range(n)})
    colour = {k: f"C{j}" for j, k in enumerate(kinds)}
    route = scenario_from_dict(campaign.base, campaign.scenario_path).route
    rn = [p[0] for p in route.waypoints_ne_m]
    re_ = [p[1] for p in route.waypoints_ne_m]
    lpp = next((cols["lpp_m"][i] for i in ok if cols.get("lpp_m") and cols["lpp_m"][i]), 0.0)
    images = []

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k in kinds:
        v = np.sort([cols["max_abs_xte_settled_m"][i] for i in ok if (cols["controller"][i] or "(none)") == k
                     and "max_abs_xte_settled_m" in cols and cols["max_abs_xte_settled_m"][i] is not None])
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", color=colour[k], label=f"{k} ({len(v)} runs)")
    _save(fig, ax, out / "cdf_settled_xte.png", "settled max |XTE| (m)", "fraction of runs",
          f"{campaign.name}: CDF of settled max |XTE| per controller")
    images.append(("CDF of settled max |XTE| per controller", "cdf_settled_xte.png"))

    metrics = [m for m in PLOT_METRICS if m in cols]
    for param in campaign.value_columns:
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2), squeeze=False)
        raw = [cols[param][i] for i in ok]
        categorical = any(isinstance(v, (str, bool)) for v in raw)
        cats = sorted({str(v) for v in raw}) if categorical else []
        for ax, m in zip(axes[0], metrics):
            for k in kinds:
                idx = [i for i in ok if (cols["controller"][i] or "(none)") == k and cols[m][i] is not None]
                x = [cols[param][i] for i in idx]
                if categorical:
                    x = [cats.index(str(v)) + 0.3 * (kinds.index(k) / max(len(kinds), 1) - 0.4) for v in x]
                ax.plot(x, [cols[m][i] for i in idx], ".", ms=3, color=colour[k], label=k)
            if categorical:
                ax.set_xticks(range(len(cats)), cats)
            ax.set_xlabel(param, fontsize=8)
            ax.set_title(m, fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        name = f"vs_{_safe_name(param)}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        images.append((f"metrics against {param}", name))

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    for i in ok:
        if cols.get("track_east_m") and cols["track_east_m"][i]:
            ax.plot(cols["track_east_m"][i], cols["track_north_m"][i], "-", lw=0.6, alpha=max(0.05, min(0.5, 20 / max(len(ok), 1))),
                    color=colour[cols["controller"][i] or "(none)"])
    for k in kinds:
        ax.plot([], [], "-", color=colour[k], label=f"{k} tracks")
    ax.plot(re_, rn, "k--", lw=1.2, label="planned route")
    ax.plot(re_[1:], rn[1:], "ks", ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    _save(fig, ax, out / "tracks_envelope.png", "east (m)", "north (m)",
          f"{campaign.name}: all {len(ok)} tracks over the planned route")
    images.append(("the envelope of all tracks over the planned route", "tracks_envelope.png"))

    worst = None
    if ok and TRACKING in cols:
        worst = max(ok, key=lambda i: (cols[TRACKING][i] if cols[TRACKING][i] is not None else -1, -cols["run_id"][i]))
        states = {"t_s": np.array(cols["track_t_s"][worst]), "north_m": np.array(cols["track_north_m"][worst]),
                  "east_m": np.array(cols["track_east_m"][worst]), "heading_deg": np.array(cols["track_heading_deg"][worst])}
        info = RunInfo(name=f"{campaign.name} run {cols['run_id'][worst]} (worst tracking |XTE|)", mode=campaign.mode,
                       route_north_m=rn, route_east_m=re_,
                       switching_radius_m=route.switch_radius_lpp * lpp, lpp_m=lpp, beam_m=lpp / 6)
        plot_track(states, info, out / "worst_track.png", outlines=0)
        images.append(("the worst run's track", "worst_track.png"))

    lines = [f"# Campaign {campaign.name}", "",
             f"Base scenario `{campaign.scenario_path}`, mode {campaign.mode}, master seed {campaign.seed}: "
             f"{summary['runs']} runs of {summary['runs_planned']} planned, {summary['failed']} failed, success rate "
             f"{100 * (summary['success_rate'] or 0):.1f} % ({summary['success_definition']}).", "",
             summary_table(summary), ""]
    if campaign.sweep and [p for p, _ in campaign.sweep] != ["controller.kind"]:
        lines += ["## Per sweep point", "", sweep_table(table, campaign), ""]
    if worst is not None:
        vals = ", ".join(f"{p} = {cols[p][worst]:.3g}" if isinstance(cols[p][worst], float) else f"{p} = {cols[p][worst]}"
                         for p in campaign.value_columns)
        lines += [f"Worst run: {cols['run_id'][worst]} (seed {cols['seed'][worst]}, {cols['controller'][worst]}; {vals}): "
                  f"largest |XTE| of its own (leg 1, turn overshoots, after the turns; `{TRACKING}`) "
                  f"{cols[TRACKING][worst]:.1f} m.", ""]
    errors = [i for i in range(n) if cols["status"][i] != "ok"]
    if errors:
        lines += ["## Failed runs", "", "| run id | error |", "|---|---|"]
        lines += [f"| {cols['run_id'][i]} | {str(cols['error'][i]).splitlines()[0][:200]} |" for i in errors[:50]]
        if len(errors) > 50:
            lines.append(f"| ... | {len(errors) - 50} more in {RESULTS} |")
        lines.append("")
    for title, name in images:
        lines += [f"## {title[0].upper() + title[1:]}", "", f"![{title}]({name})", ""]
    path = out / REPORT
    path.write_text("\n".join(lines))
    return path
