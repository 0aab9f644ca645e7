"""Benchmark of the two-process bench (not a test): `python -m benchmarks wire` or
`python -m benchmarks.bench_wire [--duration 60] [--skip-lockstep] [--skip-realtime] [--no-compare]`.

1. Lockstep over the wire on the seed route (scenarios/seed_route.toml, about 20 simulated minutes at
   dt 0.1 s, 10 Hz control): simulated time / wall time, with the wall time of the stepping loop alone
   (the plant's loop, from its first tick to DONE: `loop_wall_s` of plant_stats.json) and of the whole
   run (process start-up, report), from a run without cost probes;
   per-tick cost split of each process (encode, send, receive = waiting for the other side, decode,
   control, model, sensors, log), from a second run with both programs' ``--profile-costs``, in wall time and in CPU
   time (what the phase cost the machine: on a shared machine the wall split also counts the time
   other programs held the CPU); beside it, in the same run, the floor under it: the raw loopback
   UDP round trip between two processes and the in-process loop (`hil run --in-process`: the same
   pieces without the wire), and the ratio of the lockstep loop to it; the floor the machine allows
   (in-process time per tick plus one loopback round trip: the least a lockstep tick costs here) as
   x real time beside the goal, so the table shows whether the goal is within reach; and the
   start-up: each program's imports (``python -X importtime``), the `hil` command's own, and the
   wall time from the run's start to the first tick, to the end of the run and to the report.
2. Realtime at 20 Hz (seed route with dt 0.05 s, 20 Hz control) for ``--duration`` seconds:
   sensor-to-setpoint latency p50/p99 (plant publishes the tick -> the HIL_ACTUATOR_CONTROLS for it
   arrives at the plant's socket, by the kernel's receive stamp) and control-period jitter p50/p99
   (|period - 50 ms| of those arrivals), the plant's own delay from that stamp to the answer parsed,
   beside the raw loopback UDP round trip between two processes measured in the same run, how late
   the plant itself sent its ticks (a late tick is the machine's stall, not the wire's), how soon the
   autopilot had its orders ready, and from the plant's per-tick timing.csv the jitter's p90/p95 and
   how many samples over 1 ms sit next to a tick the plant itself sent late. Both programs run
   SCHED_FIFO (``--rt-priority``, default 20; 0 for normal scheduling) and hold the CPUs' wake-up
   latency limit at 0 us, so idle CPUs poll (``--rt-cpu-latency-us``, default 0; -1 not to hold it),
   when allowed.

3. Unless ``--no-compare``: each mode run again without its speed-ups (lockstep with
   ``--spin-polls 0``; realtime without the wake-up latency limit, then with the autopilot's
   ``--output-phase-ms 0``, then also ``--no-rehearse``), and a table of them, so what the defaults
   buy is measured on the same machine in the same minutes (docs/bench.md, Benchmark).

The figures depend on the machine and on what else runs on it; the table says the load average,
and for each realtime run the CPU time the hypervisor took from this virtual machine meanwhile
(steal time, /proc/stat; 0 on bare metal), which the guest's load average cannot show.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import re
import socket
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_route.toml"
# the bench's goals (docs/bench.md, Benchmark): lockstep >= 300x real time in the stepping loop and
# >= 200x for the whole run, encode + decode <= 60 us per tick per process, start to first tick < 1 s;
# realtime 20 Hz on loopback latency p99 < 2 ms and jitter p99 < 1 ms; each run prints met or MISSED
GOAL_LOCKSTEP_X = 300.0
GOAL_LOCKSTEP_WHOLE_X = 200.0
GOAL_CODEC_US = 60.0
GOAL_FIRST_TICK_S = 1.0
GOAL_LATENCY_P99_MS = 2.0
GOAL_JITTER_P99_MS = 1.0


def verdict(value: float, goal: float, above: bool) -> str:
    met = value >= goal if above else value < goal
    return f"{'met' if met else 'MISSED'} ({value:.2f} {'>=' if above else '<'} {goal:g} wanted)"


_ECHO = r"""
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(2048)
    if data == b"quit":
        break
    s.sendto(data, addr)
"""


def udp_round_trip(samples: int = 2000, size: int = 64) -> list[float]:
    """Raw loopback UDP round trips (s) to an echo process: the floor under any wire latency."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(2.0)
        payload = b"x" * size
        out = []
        for i in range(samples + 50):
            t0 = time.perf_counter()
            s.sendto(payload, ("127.0.0.1", port))
            s.recvfrom(2048)
            if i >= 50:  # warm-up
                out.append(time.perf_counter() - t0)
            time.sleep(0.0005)
        s.sendto(b"quit", ("127.0.0.1", port))
        s.close()
        return out
    finally:
        try:
            echo.wait(timeout=2)
        except subprocess.TimeoutExpired:
            echo.kill()


def variant(text: str, **values) -> str:
    """The seed scenario with [scenario] keys replaced (dt_s, control_rate_hz, duration_s, name)."""
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]*", f"{key} = {value!r}" if isinstance(value, str) else f"{key} = {value}", text, count=1)
        if n != 1:
            raise SystemExit(f"bench_wire: {SEED} has no '{key} =' line to vary")
    return text.replace("'", '"')


def per_tick(stats_path: pathlib.Path, key: str = "cost_ns") -> tuple[dict, int]:
    """Per-tick microseconds of each phase from a program's stats file (`key`: ``cost_ns`` wall,
    ``cost_cpu_ns`` CPU)."""
    st = json.loads(stats_path.read_text())
    n = max(1, st["ticks"])
    return {k: v / n / 1000.0 for k, v in st.get(key, {}).items()}, n


def import_seconds(module: str) -> float:
    """Wall seconds a fresh interpreter takes to import `module` (``python -X importtime``'s
    cumulative figure of it; the interpreter's own start not included)."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], capture_output=True,
                         text=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})
    for line in reversed(run.stderr.splitlines()):
        parts = line.split("|")
        if len(parts) == 3 and parts[2].strip() == module:
            return int(parts[1]) / 1e6
    raise SystemExit(f"bench_wire: python -X importtime gave no figure for {module}: {run.stderr[-300:]}")


def in_process_floor(scenario) -> float:
    """Wall seconds of the in-process loop on `scenario` (the wire's pieces without the wire), best of 2."""
    from hil.bench.closed_loop import run_in_process

    best = math.inf
    for _ in range(2):
        t0 = time.perf_counter()
        run_in_process(scenario)
        best = min(best, time.perf_counter() - t0)
    return best


def startup_figures() -> dict:
    """Imports of each program and of the `hil` command (seconds, `import_seconds`)."""
    return {"plant-emulator": import_seconds("plant_emulator.__main__"),
            "autopilot": import_seconds("autopilot.__main__"),
            "hil run": import_seconds("hil.bench.commands.run") + import_seconds("hil.bench.runner")}


def wire_unit_costs(n: int = 2000, repeats: int = 5) -> dict:
    """Hot costs (us) of the wire's units in this process: one CAN frame sent and received between
    two python-can udp_multicast buses (python-can's packing, two system calls, its unpacking), and
    one MAVLink message packed and parsed by pymavlink (HIL_ACTUATOR_CONTROLS, the answer marker).
    Hot, in a loop, the best of `repeats` rounds of `n`: a lower bound on what the same work costs
    inside a tick."""
    rounds = [_wire_unit_round(n) for _ in range(repeats)]
    return {key: min(r[key] for r in rounds) for key in rounds[0]}


def _wire_unit_round(n: int) -> dict:
    import can

    from hil.wire.bus import open_bus
    from hil.wire.codecs import mavlink as mv
    from hil.wire.node import AUTOPILOT_COMPONENT, PLANT_COMPONENT

    port = 40000 + os.getpid() % 8000
    a, b = open_bus(f"udp_multicast:{port}"), open_bus(f"udp_multicast:{port}")
    try:
        frame = can.Message(arbitration_id=0x09F11210, is_extended_id=True, data=bytes(8))
        got, t0 = 0, time.perf_counter()
        for _ in range(n):
            a.send(frame)
            while b.recv(0.0) is None:
                pass
            got += 1
        can_us = (time.perf_counter() - t0) / got * 1e6
    finally:
        a.shutdown()
        b.shutdown()
    pilot, plant = mv.MavlinkCodec(1, AUTOPILOT_COMPONENT), mv.MavlinkCodec(1, PLANT_COMPONENT)
    t0 = time.perf_counter()
    for i in range(n):
        packet = pilot.pack(mv.hil_actuator_controls(mv.ActuatorOrders(t=i * 0.1, rudder_order_rad=0.1, rpm_order=80.0,
                                                                        armed=True, lockstep=True), 0.61, 120.0))
        plant.parse(packet)
    mav_us = (time.perf_counter() - t0) / n * 1e6
    return {"can_frame_us": can_us, "mavlink_message_us": mav_us}


def _lockstep_run(scenario, out: pathlib.Path, flags: list[str], stages: dict | None = None) -> tuple[dict, float]:
    """One lockstep run of the seed route over the wire with `flags` for both programs: its metrics
    and its wall time (seconds, start-up and report included)."""
    from hil.bench.runner import run_over_wire

    wall0 = time.perf_counter()
    metrics = run_over_wire(scenario, SEED, mode="lockstep", speed=1.0, out_dir=out, progress=False,
                            child_args={"plant-emulator": flags, "autopilot": flags}, timings=stages)
    return metrics, time.perf_counter() - wall0


def lockstep_bench(out: pathlib.Path, extra: list[str], detail: bool) -> dict:
    """Lockstep runs of the seed route with `extra` flags for both programs: the speed figures from a
    run as a user makes it (no cost probes: each ``--profile-costs`` lap reads the thread's CPU clock,
    a system call), then, with `detail`, a second run with ``--profile-costs`` for the per-tick split."""
    from hil.wire.scenario import load_scenario
    from hil.wire.timing import timing_summary

    scenario = load_scenario(SEED)
    if detail:
        rtt = timing_summary(udp_round_trip())
        floor_s = in_process_floor(scenario)
        imports = startup_figures()
        units = wire_unit_costs()
    stages: dict = {}
    metrics, wall = _lockstep_run(scenario, out, list(extra), stages)
    plant_stats = json.loads((out / "plant_stats.json").read_text())
    ticks = max(1, plant_stats["ticks"])
    loop_wall = plant_stats["loop_wall_s"]
    sim = metrics["duration_s"]
    if detail:
        probed = out.with_name(out.name + "-costs")
        _lockstep_run(scenario, probed, ["--profile-costs"] + list(extra))
        plant, _ = per_tick(probed / "plant_stats.json")
        pilot, _ = per_tick(probed / "autopilot_stats.json")
        plant_cpu, _ = per_tick(probed / "plant_stats.json", "cost_cpu_ns")
        pilot_cpu, _ = per_tick(probed / "autopilot_stats.json", "cost_cpu_ns")
        probed_loop = json.loads((probed / "plant_stats.json").read_text())["loop_wall_s"]
        print(f"lockstep, seed route over the wire: {sim:.0f} s simulated, {ticks} ticks "
              f"(dt {scenario.dt_s} s, {scenario.control_rate_hz:g} Hz), reached={metrics['reached']}, "
              f"lockstep time-outs {metrics['lockstep_timeouts']}, flags: {' '.join(extra) or 'defaults'}")
        print(f"  stepping loop: {loop_wall:7.2f} s wall -> {sim / loop_wall:6.1f} x real time "
              f"({loop_wall / ticks * 1e6:.0f} us per tick)")
        print(f"  whole run    : {wall:7.2f} s wall -> {sim / wall:6.1f} x real time (with start-up, logs, report)")
        print(f"  in-process   : {floor_s:7.2f} s wall -> {sim / floor_s:6.1f} x real time (the same pieces, no wire: "
              f"the floor); lockstep loop / in-process = {loop_wall / floor_s:.2f}")
        print(f"  loopback UDP round trip between two processes: p50 {rtt.p50_ms * 1000:.0f} us, "
              f"p99 {rtt.p99_ms * 1000:.0f} us")
        # the least a lockstep tick can cost here: the in-process tick (the same pieces, no wire) plus
        # one loopback round trip (the plant's tick out, the answer back), each measured in this run
        floor_tick = floor_s / ticks + rtt.p50_ms / 1000.0
        floor_x = sim / (floor_tick * ticks)
        # the wire's own units a tick carries, at their hot cost: what no lockstep tick over this
        # wire can go below, however lean the programs (frames and messages both ways)
        frames = (plant_stats["can_sent"] + plant_stats["can_received"]) / ticks
        messages = (plant_stats["mav_sent"] + plant_stats["mav_received"]) / ticks
        traffic_tick = floor_tick + (frames * units["can_frame_us"] + messages * units["mavlink_message_us"]) / 1e6
        traffic_x = sim / (traffic_tick * ticks)
        print(f"  goals: stepping loop {verdict(sim / loop_wall, GOAL_LOCKSTEP_X, True)}, "
              f"whole run {verdict(sim / wall, GOAL_LOCKSTEP_WHOLE_X, True)}")
        print(f"  floor here: in-process {floor_s / ticks * 1e6:.0f} us + loopback round trip p50 "
              f"{rtt.p50_ms * 1000:.0f} us = {floor_tick * 1e6:.0f} us a tick -> {floor_x:.0f} x real time at best "
              f"(goal {GOAL_LOCKSTEP_X:g} x {'within' if floor_x >= GOAL_LOCKSTEP_X else 'BEYOND'} this machine's "
              f"reach); stepping loop at {sim / loop_wall / floor_x:.0%} of the floor")
        print(f"  floor with the tick's traffic: + {frames:.1f} CAN frames x {units['can_frame_us']:.1f} us "
              f"(udp_multicast send + receive, hot) + {messages:.1f} MAVLink messages x "
              f"{units['mavlink_message_us']:.1f} us (pymavlink pack + parse, hot) = {traffic_tick * 1e6:.0f} us a tick "
              f"-> {traffic_x:.0f} x real time at best (goal {GOAL_LOCKSTEP_X:g} x "
              f"{'within' if traffic_x >= GOAL_LOCKSTEP_X else 'BEYOND'} reach with this traffic); stepping loop at "
              f"{sim / loop_wall / traffic_x:.0%} of it")
        print(f"  the split below, from a second run with --profile-costs (its probes cost time too: "
              f"{probed_loop / ticks * 1e6:.0f} us per tick there)")
        phases = ["encode", "send", "receive", "decode", "control", "model", "sensors", "log", "other"]
        for title, rows in (("wall", (("plant-emulator", plant), ("autopilot", pilot))),
                            ("CPU", (("plant-emulator", plant_cpu), ("autopilot", pilot_cpu)))):
            print(f"  {'per tick, ' + title + ' (us)':<22}" + "".join(f"{p:>9}" for p in phases) + f"{'sum':>9}")
            for name, costs in rows:
                print(f"  {name:<22}" + "".join(f"{costs.get(p, 0.0):9.1f}" for p in phases)
                      + f"{sum(costs.values()):9.1f}")
        print("  (receive = waiting in select for the other process plus the recv calls; the two rows overlap in time)")
        for name, costs in (("plant-emulator", plant_cpu), ("autopilot", pilot_cpu)):
            codec = costs.get("encode", 0.0) + costs.get("decode", 0.0)
            print(f"  goal encode + decode, {name} (CPU): {verdict(codec, GOAL_CODEC_US, False)} us per tick")
        first = stages.get("first_tick", math.nan)
        print(f"  start-up (wall s): imports plant-emulator {imports['plant-emulator']:.2f}, autopilot "
              f"{imports['autopilot']:.2f}, hil run {imports['hil run']:.2f}; run start -> first tick {first:.2f} "
              f"(plant listening {stages.get('plant_listening', math.nan):.2f}, autopilot ready "
              f"{stages.get('autopilot_ready', math.nan):.2f}), -> programs ended "
              f"{stages.get('stopped', math.nan):.2f}, -> report {stages.get('report', math.nan):.2f}")
        print(f"  goal start -> first tick: {verdict(first, GOAL_FIRST_TICK_S, False)} s "
              "(plus the hil command's own interpreter start and imports)")
    return {"loop_x": sim / loop_wall, "whole_x": sim / wall}


def jitter_tail(timing_csv: pathlib.Path, over_ms: float = 1.0, late_ms: float = 0.5) -> dict:
    """From the plant's timing.csv (one row per tick): the jitter's p90 and p95 (the body, where the
    autopilot's own timing shows), how many samples exceed `over_ms`, and how many of those belong to a
    tick, or follow one, that the plant itself sent more than `late_ms` late (the machine's stall)."""
    import csv

    from hil.wire.timing import percentile

    with timing_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))[1:]  # the first tick waits for the autopilot's start
    jitter = [float(row["jitter_ms"]) for row in rows if row["jitter_ms"]]
    late = {i for i, row in enumerate(rows) if float(row["tick_late_ms"]) > late_ms}
    big = [i for i, row in enumerate(rows) if row["jitter_ms"] and float(row["jitter_ms"]) > over_ms]
    return {"jitter_p90_ms": percentile(jitter, 90), "jitter_p95_ms": percentile(jitter, 95), "over": len(big),
            "samples": len(jitter), "stalled": sum(1 for i in big if i in late or i - 1 in late)}


def realtime_bench(out: pathlib.Path, duration: float, rt_priority: int, extra: list[str], detail: bool,
                   pilot_extra: tuple[str, ...] = (), cpu_latency_us: int = -1) -> dict:
    """One realtime 20 Hz run with `extra` flags for both programs and `pilot_extra` for the autopilot
    alone, both holding the CPU wake-up latency limit at `cpu_latency_us` (-1: not held); prints the
    table if `detail`."""
    from hil.wire.timing import timing_summary
    from hil.bench.runner import run_over_wire
    from hil.wire.scenario import load_scenario

    path = out.parent / "seed_route_rt20.toml"
    path.write_text(variant(SEED.read_text(), dt_s=0.05, control_rate_hz=20.0, duration_s=float(duration)))
    rtt = timing_summary(udp_round_trip())
    flags = ((["--rt-priority", str(rt_priority)] if rt_priority else [])
             + (["--rt-cpu-latency-us", str(cpu_latency_us)] if cpu_latency_us >= 0 else []) + extra)
    metrics = run_over_wire(load_scenario(path), path, mode="realtime", speed=1.0, out_dir=out, progress=False,
                            child_args={"plant-emulator": flags, "autopilot": flags + list(pilot_extra)})
    notes = (out / "plant-emulator.stderr").read_text().splitlines()
    sched = next((line.split(": ", 1)[1] for line in notes if "SCHED" in line or "scheduling" in line), "normal scheduling")
    sched += ", " + next((line.split(": ", 1)[1] for line in notes if "wake-up latency" in line),
                         "CPU wake-up latency not limited")
    steal = metrics.get("host_steal_ms")  # the runner's, over the run (None where not known)
    rtt_after = timing_summary(udp_round_trip())
    tail = jitter_tail(out / "timing.csv")
    if detail:
        print(f"realtime, 20 Hz control over {duration:g} s (seed route, dt 0.05 s), both programs: {sched}, "
              f"flags: {' '.join(extra) or 'defaults'}" + (f", autopilot {' '.join(pilot_extra)}" if pilot_extra else ""))
        print(f"  {'figure':<38}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
        print(f"  {'sensor-to-setpoint latency':<38}{metrics['latency_p50_ms']:9.3f}{metrics['latency_p99_ms']:9.3f}"
              f"{metrics['latency_max_ms']:9.3f}")
        print(f"  {'control-period jitter |T - 50 ms|':<38}{metrics['jitter_p50_ms']:9.3f}"
              f"{metrics['jitter_p99_ms']:9.3f}{metrics['jitter_max_ms']:9.3f}")
        plant = json.loads((out / "plant_stats.json").read_text())
        if plant.get("answer_parse_samples"):
            print(f"  {'plant: answer arrived -> parsed':<38}{plant['answer_parse_p50_ms']:9.3f}"
                  f"{plant['answer_parse_p99_ms']:9.3f}{plant['answer_parse_max_ms']:9.3f}")
        if plant.get("answers_not_stamped"):
            print(f"  ({plant['answers_not_stamped']} answers had no kernel stamp: for them, arrival = parsed)")
        print(f"  {'plant tick lateness (its own pacing)':<38}{plant['tick_late_p50_ms']:9.3f}"
              f"{plant['tick_late_p99_ms']:9.3f}{plant['tick_late_max_ms']:9.3f}")
        pilot = json.loads((out / "autopilot_stats.json").read_text())
        print(f"  {'autopilot: heading in -> orders ready':<38}{pilot['ready_p50_ms']:9.3f}"
              f"{pilot['ready_p99_ms']:9.3f}{pilot['ready_max_ms']:9.3f}")
        print(f"  {'raw loopback UDP round trip (before)':<38}{rtt.p50_ms:9.3f}{rtt.p99_ms:9.3f}{rtt.max_ms:9.3f}")
        print(f"  {'raw loopback UDP round trip (after)':<38}{rtt_after.p50_ms:9.3f}{rtt_after.p99_ms:9.3f}"
              f"{rtt_after.max_ms:9.3f}")
        print(f"  jitter p90 {tail['jitter_p90_ms']:.3f} ms, p95 {tail['jitter_p95_ms']:.3f} ms; over 1 ms: "
              f"{tail['over']} of {tail['samples']}, {tail['stalled']} of them next to a tick the plant itself "
              "sent over 0.5 ms late (the machine stalled, not the wire)")
        if steal is not None:
            print(f"  steal time during the run: {steal:.0f} ms of CPU taken by the hypervisor "
                  "(stalls no program here can avoid; 0 on bare metal or a quiet host)")
        late = pilot.get("orders_after_output_instant", 0)
        if pilot.get("output_phase_ms"):
            print(f"  orders sent {pilot['output_phase_ms']:.2f} ms after the heading (fixed output instant); "
                  f"{late} of {pilot['ticks']} ticks were ready only later and sent at once")
        print(f"  goals: latency p99 {verdict(metrics['latency_p99_ms'], GOAL_LATENCY_P99_MS, False)}, "
              f"jitter p99 {verdict(metrics['jitter_p99_ms'], GOAL_JITTER_P99_MS, False)}")
    return {**{k: metrics[k] for k in ("latency_p50_ms", "latency_p99_ms", "jitter_p50_ms", "jitter_p99_ms")},
            "jitter_p95_ms": tail["jitter_p95_ms"], "steal_ms": steal}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_wire", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=60.0, help="realtime run length in seconds (default 60)")
    p.add_argument("--rt-priority", type=int, default=20,
                   help="SCHED_FIFO priority of both programs in the realtime run (0: normal scheduling)")
    p.add_argument("--rt-cpu-latency-us", type=int, default=0,
                   help="CPU wake-up latency limit both programs hold in the realtime run "
                        "(/dev/cpu_dma_latency; 0: idle CPUs poll; -1: not held)")
    p.add_argument("--skip-lockstep", action="store_true")
    p.add_argument("--skip-realtime", action="store_true")
    p.add_argument("--no-compare", dest="compare", action="store_false",
                   help="skip the runs without the speed-ups (lockstep --spin-polls 0; realtime without "
                        "the wake-up latency limit, then --output-phase-ms 0, then also --no-rehearse)")
    p.add_argument("--out", default=None, help="keep the run directories here (default: a temporary directory)")
    args = p.parse_args(argv if argv is not None else [])
    from hil.wire.errors import UserError

    try:
        return run(args)
    except UserError as exc:  # a child that died, a port in use: the bench's message, no traceback
        print(f"bench_wire: {exc}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    import compileall

    # the programs' bytecode written first (what `make bench` does too), so the start-up figures are
    # the programs', not the compiler's where the environment forbids writing it (PYTHONDONTWRITEBYTECODE)
    for package in ("hil", "autopilot", "plant_emulator"):
        compileall.compile_dir(ROOT / package, quiet=1)
    print(f"load average before: {', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="bench_wire_") as tmp:
        base = pathlib.Path(args.out) if args.out else pathlib.Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        rows = []
        if not args.skip_lockstep:
            on = lockstep_bench(base / "lockstep", [], detail=True)
            if args.compare:
                off = lockstep_bench(base / "lockstep-nospin", ["--spin-polls", "0"], detail=False)
                rows.append(("lockstep loop x real time", "spin polls auto / 0", on["loop_x"], off["loop_x"]))
                rows.append(("lockstep whole run x real time", "spin polls auto / 0", on["whole_x"], off["whole_x"]))
        if not args.skip_realtime:
            on = realtime_bench(base / "realtime", args.duration, args.rt_priority, [], detail=True,
                                cpu_latency_us=args.rt_cpu_latency_us)
            if args.compare:
                # each run drops one more speed-up than the one before, so each pair differs in one
                free = realtime_bench(base / "realtime-nolimit", args.duration, args.rt_priority, [], detail=False) \
                    if args.rt_cpu_latency_us >= 0 else on
                asap = realtime_bench(base / "realtime-asap", args.duration, args.rt_priority, [], detail=False,
                                      pilot_extra=("--output-phase-ms", "0"))
                off = realtime_bench(base / "realtime-norehearse", args.duration, args.rt_priority,
                                     ["--no-rehearse"], detail=False, pilot_extra=("--output-phase-ms", "0"))
                for key, label in (("latency_p50_ms", "latency p50 ms"), ("latency_p99_ms", "latency p99 ms"),
                                   ("jitter_p50_ms", "jitter p50 ms"), ("jitter_p95_ms", "jitter p95 ms"),
                                   ("jitter_p99_ms", "jitter p99 ms"), ("steal_ms", "steal ms")):
                    if free is not on:
                        rows.append((label, "idle poll on / off", on[key], free[key]))
                    rows.append((label, "output instant on / 0", free[key], asap[key]))
                    rows.append((label, "rehearsal on / off (0)", asap[key], off[key]))
        if rows:
            print("what the defaults buy (same machine, run one after the other):")
            print(f"  {'figure':<32}{'compared':<22}{'default':>9}{'without':>9}")
            for label, what, a, b in rows:
                digits = 3 if label.endswith(" ms") and not label.startswith("steal") else 1
                print(f"  {label:<32}{what:<22}" + "".join("        -" if x is None else f"{x:9.{digits}f}" for x in (a, b)))
    print(f"load average after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
