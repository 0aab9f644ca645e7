"""The plant-emulator process: the ship model of a scenario on the wire, as real sensors and real
steering gear and engine would be.

Each plant step (the scenario's dt) the emulator publishes the readings the sensor models
(`plant_emulator.sensors`) make due, on CAN through the DBC profile (NMEA 2000 127245 rudder position,
J1939 EEC1 shaft speed, 129025 + 129026 position and COG/SOG, 127251 rate of turn, 127250 heading) and on
MAVLink (HIL_STATE_QUATERNION: heading, and the lockstep tick marker; RAW_RPM and HIL_GPS too unless
the autopilot reads NMEA 2000, ``--source nmea2000``, as `hil run`'s does by default: nothing is
encoded that nobody reads), and applies the autopilot's orders through the steering gear and shaft
models of `plant_emulator.simulator`: rudder angle order from 127245 and RPM order from J1939 TSC1
(authoritative by default, ``--orders can``), or from HIL_ACTUATOR_CONTROLS
(``--orders mavlink``); the other source is received and logged. No order (the autopilot in
standby: 127245 with the angle order not available, or HIL_ACTUATOR_CONTROLS with the armed flag
clear) hands the rudder to the helm (`scenario_plant.helm_rudder`: the scenario's `[[helm]]`,
midships without one); the RPM stays at the last order (TSC1's requested speed not available).

On CAN the plant is the devices of a real bus (`hil.wire.node.PLANT_DEVICES`, docs/protocol.md "Device
map"), each with its own ISO NAME, address and address claim, all on the plant's one bus: the steering
gear (127245 rudder position, the plant's own address ``--address``), the gyro (127250, 127251), the
GNSS receiver (129025, 129026), the magnetic compass when the scenario declares one
(``[sensors.compass]``: 127250 magnetic, with deviation and variation) and the J1939 engine
controller at the address TSC1 goes to
(``--engine-address``; EEC1, and 127488 where the profile maps it); ``--device-address KEY=ADDR`` moves the others. Each
answers ISO Requests for its claim (60928) and its 126996 Product Information on receipt, and sends
126993 Heartbeat every 60 s of simulated time, with the step's other frames.

Clock modes (`hil.wire.clock`), one loop:

- lockstep: the tick's frames go out CAN first, MAVLink last, HIL_STATE_QUATERNION (stamped with the
  tick's simulated time) very last: it is the tick marker. The plant then waits for the autopilot's
  answer: HIL_ACTUATOR_CONTROLS stamped with the same time (sent last by the autopilot) and, with CAN
  orders, the (k+1)-th RPM-order frame (TSC1) from the autopilot (its last CAN frame of tick k). Only then does it
  step. If nothing awaited arrives for ``--lockstep-timeout`` seconds the plant keeps the previous
  orders, counts a time-out and goes on. The wall clock is never read.
- realtime / accelerated: steps are paced by the wall clock (x speed); a step is integrated as soon
  as the answer to its tick is in (so the answer acts over that step, as in lockstep), otherwise about
  2 ms before the step runs out, with the orders then in force; the next instant's readings are then
  sampled and encoded at once (the state at that instant is known), the logs written and garbage
  collected (`hil.wire.realtime.IdleCollector`), and the readings go out at the instant itself (polling, not
  sleeping, for the last 2 ms): heading frames (127251, 127250) first, since the autopilot's tick is
  slaved to the heading, then the other CAN frames, then MAVLink. The plant measures
  sensor-to-setpoint latency (wall instant the tick is due and its first frame is about to be sent ->
  arrival of the HIL_ACTUATOR_CONTROLS for that tick, which the autopilot sends after its CAN orders)
  and control-period jitter (spacing of those arrivals). The arrival is the kernel's receive stamp of
  the datagram (`hil.wire.realtime.kernel_receive_wall`, Linux), so the plant's own delay in reading and
  parsing it, recorded apart as the parse delay, is not counted against the autopilot; without a
  stamp, the instant it was parsed stands in (`answer_samples`).

Realtime rehearsal (cache warming, as in the autopilot: docs/bench.md): ``--rehearse-ms`` (default
2 ms) before each instant the plant runs, once and with no effect, the code of what comes next: the
heading frames' packing by the bus, and the receive path of the answer (the last answer's CAN order
frames unpacked and decoded, its HIL_ACTUATOR_CONTROLS parsed by a socket-free codec); and once more
the answer's receive path right after the readings are sent, while the autopilot computes (sending
evicts it). Nothing is sent; no counter but ``rehearsals`` changes. ``--no-rehearse`` turns it off.

It records, per control tick before the orders are applied (as the in-process loop does), a states.csv
row via `hil.wire.records`: the true state, the orders as received, XTE and waypoint index as the autopilot
reported them (NAV_CONTROLLER_OUTPUT, MISSION_CURRENT). It logs every CAN frame it sends and receives
(`can.log`, candump) and every MAVLink message (`mavlink.tlog`), stamped with simulated time, and writes
`plant_stats.json`. The run ends when the autopilot reports the mission complete
(MISSION_CURRENT.mission_state = COMPLETE) or at the scenario's duration.

Resuming (realtime/accelerated; the bench's `kill_plant` fault): with ``--checkpoint`` the plant
flushes can.log, mavlink.tlog and states.csv once per simulated second, after a log flush, and then
writes ``plant_checkpoint.json`` (the plant state, its counters, the logs' lengths, the wall
time), so the three logs and the counters agree at every checkpoint. ``--resume`` starts from the
checkpoint of the run in ``--out``: the logs are cut back to the checkpoint's lengths (what a killed
plant sent after its last checkpoint went on the wire but is not logged: at most a second's frames)
and appended to; the counters go on
from the checkpoint's; the ship is carried over the outage (the wall time since the checkpoint,
times the speed) with the rudder held at its angle and the shaft at its speed, as gear whose
controller is dead holds them, one states.csv row per control tick; the run then goes on from that
instant, without waiting for the autopilot's HEARTBEAT (it hears the plant's CAN frames and answers).
The sensor models start afresh (their noise from the seed). A ``RESUMED <t checkpoint> <t resumed>``
line says so before ``RUNNING``.

Signing (``--signing-key FILE``, docs/protocol.md): the HIL link signed with pymavlink's MAVLink 2
signing; everything sent is signed, and of what comes in only HEARTBEAT, RADIO_STATUS and RADIO may
come unsigned: orders unsigned, wrongly signed or replayed are refused and counted in plant_stats.json
(``signing_refused`` and by reason). The signatures' timestamps are the wall clock's; nothing the
plant computes reads them, so lockstep results stay as they are.

Stdout lines for the bench: ``LISTENING`` (the bus is open, first thing after the flags are read:
every frame sent to it from then on reaches the plant, so an autopilot started now finds its claim
and ISO Request answered, and the plant's can.log holds the same start-up frames run after run),
``RUNNING``, ``PROGRESS <t> <duration> <wp>``, ``DONE``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import pathlib
import select
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import can

from hil.wire.clock import make_clock
from hil.wire.realtime import IdleCollector, kernel_receive_wall
from hil.wire.timing import timing_summary
from hil.wire.codecs import mavlink as mav
from hil.wire.errors import UserError
from hil.wire.links import UNSIGNED_ALLOWED
from hil.wire.node import (AUTOPILOT_ADDRESS, ENGINE_ADDRESS, PLANT_ADDRESS, PLANT_COMPONENT, PLANT_DEVICES,
                           PLANT_SCHEDULED_PGNS, StreamedFrames, WireNode, pgn_schedule,
                           plant_device_addresses)
from hil.wire.process import PhaseTimer, spin_polls_for
from hil.wire.logs import CandumpWriter, TlogWriter
from hil.wire.records import append_states_csv, read_states_csv, write_states_csv
from hil.wire.scenario import Scenario

from plant_emulator.model import PlantState
from plant_emulator.wire_faults import WireFaults
from plant_emulator.scenario_plant import (Geodetic, faults_of, helm_rudder, sensor_suite_of, sensor_truth, ship_of, simulator_of, state_row,
                                          waves_of)

# realtime: how long before a tick's instant the plant stops sleeping and polls (spins) to it, so the
# readings leave on time whatever the wake-up latency of the (virtual) CPU
_RT_SPIN_BEFORE_TICK_S = 0.002
# realtime/accelerated: a tick whose readings leave more than this fraction of the wall control period
# after its instant is counted late (`late_ticks`): the period the autopilot sees is then off by more
# than a tenth. A late tick is reported, never fatal: the plant carries on from where it is.
LATE_TICK_FRACTION = 0.1
CHECKPOINT = "plant_checkpoint.json"  # --checkpoint / --resume (module doc)
CHECKPOINT_EVERY_S = 1.0  # simulated seconds between checkpoints (each costs a few file writes)


@dataclass
class TickTiming:
    """Realtime: the wall-clock record of one tick (seconds on the `time.perf_counter` clock;
    timing.csv in ms)."""
    t: float                      # simulated time of the tick
    wall: float                   # when its first frame was about to be sent
    late: float                   # how late that was after the tick's instant
    spin_lead: float | None       # how long before the instant the final spin to it began
    publish: float | None = None  # sending the tick's readings
    answer_wire: float | None = None  # when its answer (HIL_ACTUATOR_CONTROLS) arrived in the kernel
    answer_parsed: float | None = None  # when the plant had that answer parsed

    @property
    def answer_arrival(self) -> float | None:
        """The answer's arrival on the wire: the kernel's stamp, else (no stamp) when it was parsed."""
        return self.answer_wire if self.answer_wire is not None else self.answer_parsed


def answer_samples(ticks: list[TickTiming], period_wall: float) -> list[tuple]:
    """Per tick: (sensor-to-setpoint latency, control-period jitter, parse delay), seconds, None where
    not defined. Latency: the tick's readings about to be sent -> its answer's arrival; jitter:
    |spacing of that arrival and the last answered tick's - the control period|; parse delay: the
    answer's kernel stamp -> parsed by the plant (the plant's own share, not the autopilot's)."""
    out, last = [], None
    for tick in ticks:
        arrival = tick.answer_arrival
        latency = jitter = parse = None
        if arrival is not None:
            latency = arrival - tick.wall
            if last is not None:
                jitter = abs(arrival - last - period_wall)
            last = arrival
            if tick.answer_wire is not None and tick.answer_parsed is not None:
                parse = tick.answer_parsed - tick.answer_wire
        out.append((latency, jitter, parse))
    return out


@dataclass
class EmulatorOptions:
    mode: str = "lockstep"
    speed: float = 1.0
    mavlink_url: str = "udpin:127.0.0.1:14560"
    bus: str = "udp_multicast"
    open_bus: object | None = None  # the bus of `bus`, opened already (the plant's main opens it first)
    can_profile: str = "default"
    out_dir: str = "out/plant"
    orders: str = "can"
    source: str = "all"           # the autopilot's --source: nmea2000 = MAVLink carries only the tick marker
    lockstep_timeout_s: float = 2.0
    peer_timeout_s: float = 30.0
    progress_every_s: float = 10.0
    plant_address: int = PLANT_ADDRESS
    autopilot_address: int = AUTOPILOT_ADDRESS
    engine_address: int = ENGINE_ADDRESS  # the emulated J1939 engine controller, where TSC1 orders come to
    device_addresses: dict = field(default_factory=dict)  # the other devices' addresses, key -> address (--device-address)
    can_rates: dict = field(default_factory=dict)  # PGN -> Hz over the defaults (--can-rate)
    profile_costs: bool = False
    fault_crash_at_s: float | None = None
    spin_polls: int | None = None  # lockstep busy polls before blocking; None = auto (hil.wire.process.spin_polls_for)
    rt_spin_s: float = 0.003      # realtime: poll without sleeping this long after a tick, for its answer
    rehearse_s: float | None = 0.002  # realtime: rehearse this long before each instant; None = never
    wait_peer: bool = True        # wait for the autopilot's HEARTBEAT; False: a device under test that may speak only CAN
    checkpoint: bool = False      # realtime/accelerated: logs flushed and plant_checkpoint.json written every step
    resume: bool = False          # continue a killed plant's run from its checkpoint (module doc, "Resuming")
    signing_key: bytes | None = None  # --signing-key FILE: the HIL link signed (only HEARTBEAT/RADIO_STATUS unsigned)


class PlantEmulator:
    def __init__(self, scenario: Scenario, options: EmulatorOptions):
        self.scenario = scenario
        self.opt = options
        self.ship = ship_of(scenario)
        self.dt = scenario.dt_s
        self.steps_per_tick = max(1, round(scenario.control_period_s / self.dt))
        self.faults = faults_of(scenario, mode=options.mode)  # [[faults]]: one set, in the gear and the sensors
        self.sensors = sensor_suite_of(scenario, mode=options.mode, faults=self.faults)
        self.sim = simulator_of(scenario, self.ship, faults=self.faults)
        # the wire faults of [[faults]] on what the plant sends (plant_emulator.wire_faults)
        self.wire_faults = WireFaults(self.faults.faults, seed=self.faults.seed, lockstep=options.mode == "lockstep")
        self.waves = waves_of(scenario, self.ship)
        self.clock = make_clock(options.mode, options.speed if options.mode == "accelerated" else None)
        self.spin_polls = spin_polls_for(options.spin_polls, self.clock.lockstep)
        # one node per device (hil.wire.node.PLANT_DEVICES), each at its own address
        self.addresses = plant_device_addresses({"steering": options.plant_address, "engine": options.engine_address,
                                                 **options.device_addresses})
        # the magnetic compass only when the scenario declares one ([sensors.compass])
        fitted = self.sensors.config.sensors
        self.device_keys = tuple(d.key for d in PLANT_DEVICES if d.key != "compass" or "compass" in fitted)
        self.schedule = pgn_schedule(PLANT_SCHEDULED_PGNS, options.can_rates,
                                     1.0 / scenario.control_period_s)
        self.rudder_limit = self.ship.rudder_limit
        self.rpm_max = self.ship.n_max * 60.0
        st = self.sim.state
        # orders in force until the autopilot's first answer: hold what the ship does at the start
        self.rudder_order = st.delta
        self.rpm_order = st.n * 60.0
        self.mav_orders: mav.ActuatorOrders | None = None
        self.can_rudder_order: float | None = None
        self.can_rpm_order: float | None = None
        self.tsc1_count = 0
        self.xte_m = 0.0
        self.wp_index = 1
        self.mission_complete = False
        self.alerts: list = []  # the autopilot's STATUSTEXT alerts: [t, severity (MAV_SEVERITY), text]
        self.last_answer_usec = -1
        self.stats = Counter()
        self.costs = PhaseTimer(options.profile_costs)
        self.gc = IdleCollector()  # realtime only: garbage collected after the answer, not during a tick
        self._log: list = []   # (frame or message, simulated time) waiting for flush_log
        self.timing: list[TickTiming] = []    # realtime: one per tick (timing.csv, the *_ms summaries)
        self._recent_ticks: dict[int, TickTiming] = {}  # the last ticks by time_usec, for their answers
        self._spin_lead: float | None = None  # realtime: wall s before the coming instant its final spin began
        self._last_tick_wall: float | None = None
        self._answer_due_until: float | None = None
        self._answer_in = False
        self._geodetic = Geodetic(scenario.origin)  # GNSS fixes and recorded positions -> lat/lon
        self._last_gnss = ((0.0, 0.0), {"vn_mps": 0.0, "ve_mps": 0.0})
        self.ticks_done = 0
        self.rows: list[dict] = []
        self._rows_logged = 0  # --checkpoint: the rows already appended to states.csv
        self._states_file = None
        self._first_step = 0  # --resume: the step the run goes on from
        self._loop_started = 0.0  # perf_counter at the stepping loop's start (stats: loop_wall_s)
        self._next_checkpoint_t = 0.0
        # realtime rehearsal (module doc): the last answer's frames and packet
        self._answer_frames: dict = {}
        self._answer_packet: bytes | None = None

    # ------------------------------------------------------------------ setup
    def open(self) -> None:
        out = pathlib.Path(self.opt.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        # An NMEA 2000 device claims its address at power-up and answers ISO requests for the claim.
        # The plant is the devices of a real bus, each with its own NAME and address (module doc):
        # the steering gear first (the plant's own), the gyro, the GNSS receiver and the J1939
        # engine controller the TSC1 speed orders go to; they share the one bus.
        by_key = {d.key: d for d in PLANT_DEVICES}
        self.devices = {key: by_key[key].claimer(self.addresses[key]) for key in self.device_keys}
        key = self.opt.signing_key
        node = WireNode.open("plant-emulator", bus=self.opt.open_bus or self.opt.bus, mavlink_url=self.opt.mavlink_url,
                             signing=None if key is None else {"signing_key": key, "allow_unsigned": UNSIGNED_ALLOWED},
                             component=PLANT_COMPONENT, can_profile=self.opt.can_profile,
                             devices=list(self.devices.values()),
                             stats=self.stats, costs=self.costs, accept_sources=(self.opt.autopilot_address,),
                             spin_polls=self.spin_polls, schedule=self.schedule)
        node.on_can, node.on_mav = self._handle_can, self._handle_mav
        node.on_sent = lambda frame: self._log.append((frame, self._now()))
        self.node, self.profile, self.bus, self.mav = node, node.profile, node.bus, node.link
        kind, _, arg = self.opt.bus.partition(":")
        checkpoint = self._load_checkpoint(out) if self.opt.resume else None
        # candump's interface column: the SocketCAN interface, else a fixed name (never the run's port)
        self.can_log = CandumpWriter(out / "can.log", channel=(arg or "vcan0") if kind == "socketcan" else "can0",
                                     append=checkpoint is not None)
        self.tlog = TlogWriter(out / "mavlink.tlog", append=checkpoint is not None)
        if self.opt.checkpoint:
            self._states_file = open(out / "states.csv", "a" if checkpoint is not None else "w", newline="")
            if checkpoint is None:
                append_states_csv(self._states_file, [], header=True)
        kernel_receive_wall(self.mav.conn.port)  # turns the kernel's receive stamps on
        node.start()

    def close(self) -> None:
        self.node.close(*(log.close for log in (getattr(self, "can_log", None), getattr(self, "tlog", None),
                                                self._states_file) if log is not None))

    # ------------------------------------------------------------------ checkpoint and resume
    def _load_checkpoint(self, out: pathlib.Path) -> dict:
        """--resume: the killed run's checkpoint; its logs cut back to the checkpoint's lengths, its
        recorded rows, counters and last orders taken over, the plant state set (module doc)."""
        path = out / CHECKPOINT
        try:
            ck = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"plant-emulator: --resume needs {path} from a run with --checkpoint ({exc})") from None
        for name, key in (("can.log", "can_log_bytes"), ("mavlink.tlog", "tlog_bytes"), ("states.csv", "states_bytes")):
            with open(out / name, "r+b") as f:
                f.truncate(int(ck[key]))
        self.rows = read_states_csv(out / "states.csv")
        self._rows_logged = len(self.rows)
        self.sim.state = PlantState(**ck["state"])
        self.stats.update(ck["stats"])
        self.wire_faults.injected.update(ck.get("injected", {}))
        self.alerts = list(ck.get("alerts", []))
        self.xte_m, self.wp_index, self.ticks_done = ck["xte_m"], ck["wp_index"], ck["ticks_done"]
        self.stats["resumed"] = self.stats.get("resumed", 0) + 1
        self._checkpoint = ck
        return ck

    def write_checkpoint(self) -> None:
        """After a flush of the logs: the plant as it is now and the logs' lengths (module doc)."""
        out = pathlib.Path(self.opt.out_dir)
        self.can_log.flush()
        self.tlog.flush()
        append_states_csv(self._states_file, self.rows[self._rows_logged:])
        self._rows_logged = len(self.rows)
        st = self.sim.state
        ck = {"wall": time.time(), "t": st.t, "state": dataclasses.asdict(st), "xte_m": self.xte_m,
              "wp_index": self.wp_index, "ticks_done": self.ticks_done, "stats": dict(self.stats),
              "injected": dict(self.wire_faults.injected), "alerts": self.alerts,
              "can_log_bytes": (out / "can.log").stat().st_size, "tlog_bytes": (out / "mavlink.tlog").stat().st_size,
              "states_bytes": self._states_file.tell()}
        tmp = out / (CHECKPOINT + ".tmp")
        tmp.write_text(json.dumps(ck))
        os.replace(tmp, out / CHECKPOINT)

    def _carry_over_outage(self) -> float:
        """--resume: the ship from the checkpoint to now (wall time since it x speed), gear and shaft
        held; one row per control tick. Returns the simulated time the run goes on from."""
        ck = self._checkpoint
        sim = self.sim
        t_resume = ck["t"] + max(0.0, time.time() - ck["wall"]) * self.clock.speed
        step = round(sim.state.t / self.dt)
        self.rudder_order, self.rpm_order = sim.state.delta, sim.state.n * 60.0
        while sim.state.t < t_resume - 1e-9:
            if step % self.steps_per_tick == 0 and (not self.rows or sim.state.t > self.rows[-1]["t_s"] + 1e-6):
                self.record(sim.state)
            sim.step(self.rudder_order, self.rpm_order / 60.0)
            step += 1
        self._first_step = step
        print(f"RESUMED {ck['t']:.3f} {sim.state.t:.3f}", flush=True)
        return sim.state.t

    # ------------------------------------------------------------------ wire out
    def _now(self) -> float:
        return self.sim.state.t

    def _pack_mav(self, msg, out: list) -> None:
        out.append((msg, self.mav.pack(msg)))

    def _send_burst(self, frames: list, packets: list, t: float) -> None:
        """Everything encoded first, then sent back to back: the receiver wakes once per burst
        instead of once per datagram (each wake-up of a sleeping peer costs the sender dearly).
        The wire faults act here (`plant_emulator.wire_faults`): what is sent, counted (``can_sent``)
        and logged (can.log, mavlink.tlog) is what goes on the wire, after them."""
        if self.wire_faults:
            # the held items due go out with the step's first burst of their kind (or an empty one)
            if frames or not packets:
                frames = self.wire_faults.can(t, frames)
            if packets or not frames:
                packets = self.wire_faults.mavlink(t, packets)
        self.node.burst(frames, [buf for _msg, buf in packets])
        self._record_sent(frames, packets, t)

    def _record_sent(self, frames: list, packets: list, t: float) -> None:
        """Count and queue for the logs what went on the wire at `t`."""
        self.stats["can_sent"] += len(frames)
        self.stats["mav_sent"] += len(packets)
        self._log.extend((frame, t) for frame in frames)
        self._log.extend((msg, t) for msg, _buf in packets)

    def flush_log(self) -> None:
        """Write what was sent and received since the last flush, in that order, each entry stamped
        with the simulated time it happened at. Called after `publish`, so logging is never between an
        answer's arrival and the next tick going out (the latency path)."""
        for item, t in self._log:
            if isinstance(item, can.Message):
                self.can_log.write(item, timestamp=t)
            else:
                self.tlog.write(item, time_usec=mav.time_to_usec(t))
        self._log.clear()
        if self._states_file is not None and self.sim.state.t >= self._next_checkpoint_t - 1e-9:
            self.write_checkpoint()
            self._next_checkpoint_t = self.sim.state.t + CHECKPOINT_EVERY_S
        self.costs.lap("log")

    def encode_tick(self, readings, t: float) -> tuple[list, list, list]:
        """The readings at `t` encoded: (heading frames, other CAN frames, MAVLink packets). The
        heading frames are 127251 rate of turn and 127250 heading. Nothing is sent, except in
        lockstep without wire faults: there the CAN frames go out as they are encoded, in the
        lockstep order (the heading last), and come back as one `StreamedFrames` list, the heading
        frames' list empty (`publish` then sends the MAVLink packets only)."""
        by = {r.sensor: r.values for r in readings}
        self.costs.lap("other")
        gnss_latlon = None
        if "gnss" in by:
            g = by["gnss"]
            gnss_latlon = self._geodetic(g["north_m"], g["east_m"])
            self._last_gnss = (gnss_latlon, g)
        if self.clock.lockstep and not self.wire_faults:
            frames = heading_frames = self.node.streaming()
        else:
            heading_frames, frames = [], []
        packets: list = []
        encode, devices = self.node.encode, self.devices  # each reading from the device that makes it
        self.node.heartbeat(t, frames)  # 126993 of each device, every 60 s
        if "rudder" in by:
            encode({"rudder_position": by["rudder"]["rudder_rad"]}, frames, t=t, device=devices["steering"])
        if "shaft" in by:
            encode({"rpm": by["shaft"]["rpm"]}, frames, t=t, device=devices["engine"])
        if gnss_latlon is not None:
            g = by["gnss"]
            encode({"lat": gnss_latlon[0], "lon": gnss_latlon[1]}, frames, t=t, device=devices["gnss"])
            encode({"cog": g["cog_rad"], "sog": g["sog_mps"]}, frames, t=t, device=devices["gnss"])
        if "compass" in by:  # magnetic, with its deviation and variation (a receiver adds both back)
            c = by["compass"]
            encode({"heading": c["heading_rad"]}, frames, t=t, device=devices["compass"],
                   fields={"Reference": 1, "Deviation": c["deviation_rad"], "Variation": c["variation_rad"]})
        if "heading" in by:
            h = by["heading"]
            encode({"yaw_rate": h["yaw_rate_radps"]}, heading_frames, t=t, device=devices["gyro"])
            encode({"heading": h["heading_rad"]}, heading_frames, t=t, device=devices["gyro"])
        mav_sensors = self.opt.source != "nmea2000"  # else nobody reads HIL_GPS and RAW_RPM: not encoded
        if mav_sensors and "shaft" in by:
            self._pack_mav(mav.raw_rpm(mav.ShaftSpeed(rpm=by["shaft"]["rpm"])), packets)
        if mav_sensors and gnss_latlon is not None:
            g = by["gnss"]
            self._pack_mav(mav.hil_gps(mav.GpsFix(t=t, lat_deg=gnss_latlon[0], lon_deg=gnss_latlon[1],
                                                  vn=g["vn_mps"], ve=g["ve_mps"], cog=g["cog_rad"], sog=g["sog_mps"])),
                           packets)
        if "heading" in by:
            h = by["heading"]
            (lat, lon), g = self._last_gnss
            self._pack_mav(mav.hil_state_quaternion(mav.Attitude(
                t=t, heading_rad=h["heading_rad"], yaw_rate_radps=h["yaw_rate_radps"], lat_deg=lat, lon_deg=lon,
                vn=g["vn_mps"], ve=g["ve_mps"], speed_through_water=self.sim.state.speed_through_water)), packets)
        self.costs.lap("encode")
        if isinstance(frames, StreamedFrames):
            return [], frames, packets
        return heading_frames, frames, packets

    def publish(self, encoded: tuple[list, list, list], t: float) -> None:
        """Send a tick encoded by `encode_tick`. Lockstep: CAN frames first (heading last), then
        MAVLink (HIL_STATE_QUATERNION last: the tick marker). Realtime/accelerated: the heading
        frames first (the autopilot's control tick is slaved to the heading, so it can start at
        once, as on a real bus where the gyro does not wait for the GNSS), then the other CAN
        frames, then MAVLink."""
        heading_frames, frames, packets = encoded
        if isinstance(frames, StreamedFrames):  # lockstep: sent already, as they were encoded
            self._record_sent(frames, [], t)
        elif self.clock.lockstep:
            self._send_burst(frames + heading_frames, [], t)  # CAN out first: an NMEA 2000 autopilot can start on the heading
        else:
            self._send_burst(heading_frames, [], t)
            self._send_burst(frames, [], t)
        self._send_burst([], packets, t)

    # ------------------------------------------------------------------ wire in
    def _handle_mav(self, msg) -> None:
        mtype = msg.get_type()
        self._log.append((msg, self._now()))
        self.stats["mav_received"] += 1
        if mtype == "HIL_ACTUATOR_CONTROLS":
            orders = mav.parse_hil_actuator_controls(msg, self.rudder_limit, self.rpm_max)
            if orders is None:
                self.stats["mav_bad_orders"] += 1
                return
            self.mav_orders = orders
            self.last_answer_usec = int(msg.time_usec)
            if not self.clock.lockstep:
                parsed = time.perf_counter()
                # the kernel's stamp is this message's only if it was the first of the datagram read
                # last (pymavlink parses a datagram's messages one call at a time)
                wire = kernel_receive_wall(self.mav.conn.port) if self.node.mav_buffer_was_empty else None
                self.stats["answers_kernel_stamped" if wire is not None else "answers_not_stamped"] += 1
                self._answer_packet = msg.get_msgbuf()
                self._answer_due_until = None
                self._answer_in = True
                # the tick answered: by its time stamp when the autopilot takes its time from MAVLink,
                # else (its own clock) the latest tick
                tick = self._recent_ticks.pop(int(msg.time_usec), None) or (self.timing[-1] if self.timing else None)
                if tick is not None and tick.answer_parsed is None:
                    tick.answer_wire, tick.answer_parsed = wire, parsed
                else:
                    self.stats["answers_extra"] += 1  # a second answer to a tick: logged, not timed
            if self.opt.orders == "mavlink":
                if orders.armed:
                    self.rudder_order, self.rpm_order = orders.rudder_order_rad, orders.rpm_order
                else:  # no order (the autopilot in standby): the helm holds the rudder, the engine as it was
                    self.rudder_order = helm_rudder(self.scenario, self.sim.state.t)
                    self.stats["orders_helm"] += 1
        elif mtype == "NAV_CONTROLLER_OUTPUT":
            self.xte_m = float(msg.xtrack_error)
        elif mtype == "STATUSTEXT":
            self.alerts.append([self._now(), int(msg.severity), str(msg.text).rstrip("\x00")])
        elif mtype == "MISSION_CURRENT":
            self.wp_index = int(msg.seq)
            if getattr(msg, "mission_state", 0) == mav.mavlink2.MISSION_STATE_COMPLETE:
                self.mission_complete = True

    def _handle_can(self, frame) -> None:
        self._log.append((frame, self._now()))
        self.stats["can_received"] += 1
        decoded = self.node.decode(frame)
        if decoded is None:
            return
        v = decoded.values
        if not self.clock.lockstep:
            self._answer_frames[decoded.message] = frame  # rehearsed before the next instant
        if "rpm_order" in v:  # TSC1 in the shipped profiles: the last CAN frame of an answer
            if v.get("rpm_order") is not None:
                self.can_rpm_order = v["rpm_order"]
            self.tsc1_count += 1
        elif "rudder_order" in v:
            self.can_rudder_order = v["rudder_order"]  # None: not available, no order (standby)
            if v["rudder_order"] is None and self.opt.orders == "can":
                self.stats["orders_helm"] += 1
        if self.opt.orders == "can":
            if self.can_rudder_order is not None:
                self.rudder_order = self.can_rudder_order
            elif "rudder_order" in v:  # the helm holds the rudder
                self.rudder_order = helm_rudder(self.scenario, self.sim.state.t)
            if self.can_rpm_order is not None:
                self.rpm_order = self.can_rpm_order

    def drain(self, timeout: float = 0.0) -> bool:
        """Handle everything waiting (`hil.wire.node.WireNode.drain`, select up to `timeout` s for the
        first). True if anything came."""
        return self.node.drain(timeout)

    def wait_peer(self) -> None:
        """Wait for the autopilot's HEARTBEAT (so udpin knows where to send) before the first tick."""
        remaining = self.opt.peer_timeout_s
        step = 0.1
        while remaining > 0:
            ready, _, _ = select.select(self.node.fds[:1], [], [], step)
            remaining -= step
            if not ready:
                continue
            msg = self.mav.conn.recv_msg()
            while msg is not None:
                if msg.get_type() == "HEARTBEAT":
                    self.tlog.write(msg, time_usec=0)
                    return
                msg = self.mav.conn.recv_msg()
        raise UserError(f"plant-emulator: no HEARTBEAT from an autopilot on {self.opt.mavlink_url} "
                        f"within {self.opt.peer_timeout_s:g} s")

    def wait_answer(self, t: float) -> None:
        """Lockstep: block until the answer to the tick at `t` is in (see module doc) or time out."""
        want_usec = mav.time_to_usec(t)
        want_tsc1 = self.ticks_done + 1
        while True:
            mav_ok = self.last_answer_usec >= want_usec
            can_ok = self.opt.orders != "can" or self.tsc1_count >= want_tsc1
            if mav_ok and can_ok:
                return
            if not self.drain(self.opt.lockstep_timeout_s):
                self.stats["lockstep_timeouts"] += 1
                print(f"plant-emulator: lockstep tick t={t:.3f} s: no answer within {self.opt.lockstep_timeout_s:g} s "
                      f"(MAVLink {'in' if mav_ok else 'missing'}, CAN orders {'in' if can_ok else 'missing'}); "
                      f"keeping the previous orders", file=sys.stderr)
                if self.stats["lockstep_timeouts"] >= max(3, int(self.opt.peer_timeout_s / self.opt.lockstep_timeout_s)):
                    refused = self.stats["signing_refused"]
                    raise UserError("plant-emulator: the autopilot stopped answering (lockstep time-outs)"
                                    + (f"; {refused} of its MAVLink messages were refused by signing (unsigned "
                                       f"{self.stats['signing_refused_unsigned']}, another key "
                                       f"{self.stats['signing_refused_wrong_key']}, replayed "
                                       f"{self.stats['signing_refused_replayed']}): give both programs the same "
                                       "--signing-key" if refused else ""))
                if self.opt.orders == "can":
                    self.tsc1_count = max(self.tsc1_count, want_tsc1)
                return

    # ------------------------------------------------------------------ the loop
    def record(self, state: PlantState) -> None:
        self.rows.append(state_row(state, self._geodetic(state.north, state.east), self.rudder_order,
                                   self.rpm_order, self.xte_m, self.wp_index, self.waves))

    def run(self) -> int:
        opt, clock, sim = self.opt, self.clock, self.sim
        duration = self.scenario.duration_s
        if opt.resume:
            from hil.wire.clock import PacedClock

            t0 = self._carry_over_outage()
            self.clock = clock = PacedClock(self.clock.speed, t0=t0)
        elif opt.wait_peer:
            self.wait_peer()
        print("RUNNING", flush=True)
        clock.start()
        if not opt.resume:
            self.ticks_done = 0
        step = first_step = self._first_step
        next_progress = sim.state.t
        self.costs.start()
        self._loop_started = time.perf_counter()  # the stepping loop's wall time, for the stats only
        if not clock.lockstep:
            self.gc.start()
        prepared = None  # realtime: (step, readings, encoded tick) made ready before its instant
        while True:
            if not clock.lockstep and step > first_step:
                # realtime: the step from the last instant is integrated as soon as the answer to that
                # tick is in (so it acts over the step, as in lockstep), else just before the next
                # instant with the orders then in force; the next tick's readings are then sampled and
                # encoded at once (the state at the instant is known), the log written, and the
                # readings go out at the instant itself (a spin to the deadline)
                t = sim.state.t + self.dt
                stepped = False
                # the spin to the instant starts early enough to hold the rehearsal (--rehearse-ms)
                spin_from = max(_RT_SPIN_BEFORE_TICK_S, opt.rehearse_s or 0.0)
                while clock.seconds_until(t) > spin_from:
                    if not stepped and self._answer_in:
                        sim.step(self.rudder_order, self.rpm_order / 60.0)
                        stepped = True
                        self.costs.lap("model")
                        prepared = self._prepare(step)
                        self.flush_log()
                        self.gc.collect()
                        continue
                    if self._answer_due_until is not None and time.perf_counter() < self._answer_due_until:
                        # the answer is due within a few ms: poll instead of sleeping, so its arrival
                        # is not delayed by the wake-up of an idle (virtual) CPU
                        self.drain(0.0)
                        continue
                    self._answer_due_until = None
                    # the clock read again: the work since the loop's test may have used up the time
                    # left (a plant running late), and a wait is never negative
                    wait = clock.seconds_until(t) - spin_from
                    if wait <= 0:
                        break
                    self.drain(wait)
                if not stepped:
                    self.drain(0.0)
                    sim.step(self.rudder_order, self.rpm_order / 60.0)
                    self.costs.lap("model")
                    prepared = self._prepare(step)
                    self.flush_log()
                # spin (polling the sockets) to the instant: no sleep whose wake-up would be late;
                # the rehearsal of what comes next on the way
                rehearsed = opt.rehearse_s is None
                self._spin_lead = clock.wall_of(t) - time.perf_counter()
                while True:
                    left = clock.seconds_until(t)
                    if left <= 0:
                        break
                    if not rehearsed and left <= opt.rehearse_s:
                        self.rehearse(prepared[2][0])
                        rehearsed = True
                        continue
                    self.drain(0.0)
                self.costs.lap("wait")
            state = sim.state
            t = state.t
            clock.advance_to(t)
            if opt.fault_crash_at_s is not None and t >= opt.fault_crash_at_s:
                raise RuntimeError(f"fault injection: plant-emulator crashes at t={t:.2f} s (--fault-crash-at)")
            tick = step % self.steps_per_tick == 0
            if prepared is not None and prepared[0] == step:
                _step, readings, encoded = prepared
            else:
                _step, readings, encoded = self._prepare(step)
            prepared = None
            if tick and not clock.lockstep:
                self._last_tick_wall = time.perf_counter()
                self._answer_due_until = self._last_tick_wall + self.opt.rt_spin_s if self.opt.rt_spin_s > 0 else None
                self._answer_in = False
                self.timing.append(TickTiming(t, self._last_tick_wall, self._last_tick_wall - clock.wall_of(t),
                                              self._spin_lead))
                self._recent_ticks[mav.time_to_usec(t)] = self.timing[-1]
                if len(self._recent_ticks) > 64:
                    self._recent_ticks.pop(next(iter(self._recent_ticks)))
            self.costs.lap("sensors")
            self.publish(encoded, t)
            if tick and not clock.lockstep:
                self.timing[-1].publish = time.perf_counter() - self._last_tick_wall
                if opt.rehearse_s is not None:
                    self.rehearse(())  # the answer's receive path again: sending the readings evicted it
            if clock.lockstep:
                self.flush_log()
            if tick:
                if clock.lockstep:
                    self.wait_answer(t)
                else:
                    self.drain(0.0)
                self.record(state)
                self.ticks_done += 1
                self.costs.lap("other")
                if t >= next_progress:
                    print(f"PROGRESS {t:.1f} {duration:.1f} {self.wp_index}", flush=True)
                    next_progress = t + opt.progress_every_s
                if self.mission_complete or t >= duration - 1e-9:
                    break
            elif not clock.lockstep:
                self.drain(0.0)
            self.costs.lap("other")
            if clock.lockstep:
                sim.step(self.rudder_order, self.rpm_order / 60.0)
                self.costs.lap("model")
            step += 1
        self.finish(step)
        print("DONE", flush=True)
        return 0

    def rehearse(self, heading_frames: list | tuple) -> None:
        """Run the code of the next instant and its answer once, with no effect (module doc): the
        heading frames through the bus's packing (none: only the answer's part), the last answer's CAN
        frames through unpacking and the DBC, its HIL_ACTUATOR_CONTROLS through MAVLink parsing. A
        failure switches the rehearsal off (said once on stderr); it never stops the plant."""
        node = self.node
        with node.rehearsal(self.opt):
            node.rehearse_send(heading_frames)
            node.rehearse_receive(self._answer_frames.values(), self._answer_packet,
                                  lambda msg: mav.parse_hil_actuator_controls(msg, self.rudder_limit, self.rpm_max))

    def _prepare(self, step: int) -> tuple:
        """The sensor readings due at `step` (the state now in `sim`) and their encoded frames."""
        state = self.sim.state
        readings = self.sensors.readings(step, state.t, sensor_truth(state, self.waves))
        self.costs.lap("sensors")
        return step, readings, self.encode_tick(readings, state.t)

    def finish(self, steps: int) -> None:
        out = pathlib.Path(self.opt.out_dir)
        try:
            self.flush_log()
        except Exception:  # a log that cannot be written must not hide the results
            pass
        write_states_csv(out / "states.csv", self.rows)
        stats = {"mode": self.clock.mode, "speed": None if self.clock.lockstep else self.clock.speed,
                 "steps": steps, "ticks": self.ticks_done, "orders": self.opt.orders,
                 "mission_complete": self.mission_complete, **{k: v for k, v in self.stats.items()},
                 "loop_wall_s": round(time.perf_counter() - self._loop_started, 6) if self._loop_started else None,
                 "can_stats": dict(self.profile.stats), "alerts": self.alerts}
        if self.wire_faults:
            stats["injected"] = dict(self.wire_faults.injected)
            stats["injected_held_at_end"] = self.wire_faults.held
        if not self.clock.lockstep:
            period_wall = self.scenario.control_period_s / self.clock.speed
            per_tick = answer_samples(self.timing, period_wall)
            # the first answer waited for the autopilot's start: left out of the summaries
            samples = [row for row in per_tick if row[0] is not None][1:]
            stats.update(timing_summary([lat for lat, _j, _p in samples]).as_dict("latency"))
            stats.update(timing_summary([j for _l, j, _p in samples[1:]]).as_dict("jitter"))
            stats.update(timing_summary([p for _l, _j, p in samples if p is not None]).as_dict("answer_parse"))
            stats.update(timing_summary([tick.publish for tick in self.timing if tick.publish is not None])
                         .as_dict("publish"))
            late = [tick.late for tick in self.timing[1:]]
            stats.update(timing_summary(late).as_dict("tick_late"))
            stats["control_period_wall_s"] = period_wall
            stats.update(late_ticks_summary(late, period_wall))
            if stats["late_ticks"]:
                print(f"plant-emulator: {stats['late_ticks']} of {len(late)} ticks went out late (more than "
                      f"{stats['late_tick_tolerance_ms']:.3g} ms after their instant; p99 "
                      f"{stats['tick_late_p99_ms']:.3g} ms, worst {stats['tick_late_max_ms']:.3g} ms): "
                      f"this machine did not keep up with speed {self.clock.speed:g}", file=sys.stderr)
            write_timing_csv(out / "timing.csv", self.timing, per_tick)
        if self.costs.enabled:
            stats.update(self.costs.as_stats())
        (out / "plant_stats.json").write_text(json.dumps(stats, indent=2) + "\n")


def late_ticks_summary(late: list[float], period_wall: float) -> dict:
    """How many ticks went out late: `late` holds each tick's seconds after its instant; late is more
    than `LATE_TICK_FRACTION` of the wall control period. The p99 and worst lateness are in the
    ``tick_late_*`` summary beside it."""
    tolerance = LATE_TICK_FRACTION * period_wall
    return {"late_ticks": sum(1 for x in late if x > tolerance), "late_tick_tolerance_ms": 1000.0 * tolerance}


def write_timing_csv(path: pathlib.Path, ticks: list[TickTiming], samples: list[tuple]) -> None:
    """Realtime: one row per tick, the figures behind the latency and jitter summaries (docs/bench.md):
    the tick's wall instant on the machine's monotonic clock (`wall_s`, CLOCK_MONOTONIC as
    `time.perf_counter` on Linux, to line ticks up with other traces), how late its readings went out
    after its instant, how long sending them took, the sensor-to-setpoint latency of its answer and
    the control-period jitter against the last answered tick (both blank where no answer to that tick
    came), the plant's own delay from the answer's kernel stamp to having it parsed (these three from
    `samples`, `answer_samples(ticks, period)` computed once by the caller), and how long before the
    instant the plant was done with the last step and began its final spin to it (negative: it was
    still busy, or not running, at the instant)."""
    with path.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["t_s", "wall_s", "tick_late_ms", "publish_ms", "latency_ms", "jitter_ms", "parse_ms",
                      "spin_lead_ms"])
        for tick, (latency, jitter, parse) in zip(ticks, samples):
            out.writerow([f"{tick.t:.3f}", f"{tick.wall:.6f}"] + ["" if v is None else f"{1000.0 * v:.4f}"
                          for v in (tick.late, tick.publish, latency, jitter, parse, tick.spin_lead)])
