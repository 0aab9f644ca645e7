"""A chart plotter's leg (autopilot.plotter, autopilot.plotter_link): NMEA 0183 sentences as OpenCPN
sends them (built with pynmea2) give the leg; bad checksums and malformed sentences are counted, never
raised; the origin rule (a known waypoint, else the ship at leg start); NMEA 2000 129284/129285/129283
through the DBC (bytes as canboat's analyzer reads them) and the plotter source policy; HDT/ROT/RSA
replies; the socket shell over real loopback UDP and TCP; the silent plotter: alert, then NAV ->
HEADING, no silent return to NAV."""

import math
import socket
import time

import pynmea2
import pytest

from hil.wire.codecs.can import CanProfile
from hil.wire.geodesy import GeoOrigin, to_geodetic, to_local

from autopilot.core import Autopilot
from autopilot.modes import HEADING, NAV
from autopilot.plotter import PlotterInput, parse_plotter_url, reply_sentences
from autopilot.plotter_link import PlotterLink
from autopilot.sources import source_policy_from_table

from test_autopilot_alarms import ORIGIN, config, meas  # noqa: E402  (the same ship and measurements)


def dm(value: float, lat: bool) -> tuple:
    """Degrees as NMEA's ddmm.mmmm (or dddmm.mmmm) and hemisphere."""
    a = abs(value)
    deg = int(a)
    text = f"{deg:0{2 if lat else 3}d}{(a - deg) * 60.0:07.4f}"
    return text, ("N" if value >= 0 else "S") if lat else ("E" if value >= 0 else "W")


def rmb(origin_id, dest_id, lat, lon, xte_nm=0.01, steer="L", status="A", talker="EC") -> str:
    la, ns = dm(lat, True)
    lo, ew = dm(lon, False)
    return str(pynmea2.RMB(talker, "RMB", (status, f"{xte_nm:.3f}", steer, origin_id, dest_id, la, ns, lo, ew,
                                          "1.5", "45.0", "7.0", "V")))


def apb(dest_id, xte_nm=0.02, steer="R") -> str:
    return str(pynmea2.APB("EC", "APB", ("A", "A", f"{xte_nm:.3f}", steer, "N", "V", "V", "45.0", "T", dest_id,
                                         "45.0", "T", "45.0", "T")))


def geo(north, east):
    return to_geodetic(north, east, ORIGIN)


def test_rmb_gives_the_leg_from_the_ship_then_from_the_previous_destination():
    p = PlotterInput()
    ship = geo(0.0, 0.0)
    leg = p.feed_line(rmb("001", "002", *geo(1000.0, 1000.0)), 1.0, ship)
    assert leg.origin_from == "ship" and leg.origin == pytest.approx(ship)
    assert leg.destination == pytest.approx(geo(1000.0, 1000.0), abs=1e-6)  # 1e-4 minute ~ 0.2 m
    assert p.xte_m == pytest.approx(0.01 * 1852.0)                           # steer left: ship to starboard
    assert p.stats["nmea0183_RMB"] == 1 and p.leg_t == 1.0
    # the same leg again refreshes it; a moving ship does not move its origin
    again = p.feed_line(rmb("001", "002", *geo(1000.0, 1000.0)), 2.0, geo(50.0, 60.0))
    assert again is leg and p.leg_t == 2.0
    # APB names the destination only: a refresh of the leg, and the plotter's XTE (steer right: port)
    assert p.feed_line(apb("002"), 3.0, ship) is leg and p.leg_t == 3.0 and p.xte_m == pytest.approx(-0.02 * 1852.0)
    assert p.feed_line(apb("009"), 4.0, ship) is None and p.leg_t == 3.0
    # the plotter advances: origin 002 is the previous destination
    nxt = p.feed_line(rmb("002", "003", *geo(1000.0, 3000.0)), 5.0, geo(990.0, 995.0))
    assert nxt.origin_from == "waypoint" and nxt.origin == leg.destination
    n, e = to_local(*nxt.destination, ORIGIN)
    assert (n, e) == pytest.approx((1000.0, 3000.0), abs=0.3)
    # RMC and XTE are read and counted, they do not carry the leg
    rmc = str(pynmea2.RMC("GP", "RMC", ("120000", "A", *dm(ship[0], True), *dm(ship[1], False), "14.0", "45.0",
                                        "161226", "", "")))
    xte = str(pynmea2.XTE("GP", "XTE", ("A", "A", "0.05", "L", "N")))
    assert p.feed_line(rmc, 6.0, ship) is None and p.feed_line(xte, 6.0, ship) is None
    assert p.stats["nmea0183_RMC"] == 1 and p.stats["nmea0183_XTE"] == 1 and p.leg_t == 5.0
    assert p.xte_m == pytest.approx(0.05 * 1852.0)


def test_bad_sentences_are_counted_never_raised():
    p = PlotterInput()
    good = rmb("001", "002", *geo(1000.0, 0.0))
    body, checksum = good.split("*")
    bad = [body + "*" + ("00" if checksum != "00" else "01"),   # wrong checksum
           body,                                                 # no checksum: not trusted for steering
           "$ECRMB,A,0.01,L,001,002,garbage*" + f"{pynmea2.NMEASentence.checksum('ECRMB,A,0.01,L,001,002,garbage'):02X}",
           "hello", "$" + "A" * 300, b"\xff\xfe$\x00"]
    for line in bad:
        assert p.feed_line(line, 1.0, geo(0.0, 0.0)) is None
    assert p.stats["nmea0183_bad_checksum"] == 2
    assert p.stats["nmea0183_bad_sentence"] == 4
    assert p.leg is None
    no_direction = rmb("001", "002", *geo(1000.0, 0.0), steer="")          # XTE without a direction:
    assert p.feed_line(no_direction, 0.5, geo(0.0, 0.0)) is not None and p.xte_m is None   # the leg, no XTE
    p = PlotterInput()
    invalid = rmb("001", "002", *geo(1000.0, 0.0), status="V")              # the plotter: not valid
    assert p.feed_line(invalid, 1.0, geo(0.0, 0.0)) is None and p.stats["nmea0183_invalid"] == 1
    gga = str(pynmea2.GGA("GP", "GGA", ("120000", "3848.000", "N", "12200.000", "W", "1", "08", "1.0", "0", "M",
                                        "0", "M", "", "")))
    assert p.feed_line(gga, 1.0) is None and p.stats["nmea0183_ignored"] == 1
    # no ship position and an unknown origin: no leg yet (counted)
    assert p.feed_line(good, 1.0, (None, None)) is None and p.stats["plotter_no_origin"] == 1
    assert p.feed_line(good, 2.0, geo(0.0, 0.0)) is not None


def test_plotter_urls():
    assert parse_plotter_url("udpin:127.0.0.1:10110") == parse_plotter_url("udpin:127.0.0.1")
    assert parse_plotter_url("tcp:[::1]:2947").host == "::1" and parse_plotter_url("tcp:[::1]:2947").port == 2947
    for bad in ("udp:127.0.0.1:10110", "tcp:", "udpin:127.0.0.1:0", "udpin:127.0.0.1:x", "serial:/dev/ttyUSB0"):
        with pytest.raises(ValueError):
            parse_plotter_url(bad)


def test_replies_are_checked_sentences_the_plotter_reads():
    lines = reply_sentences(math.radians(123.4), math.radians(-0.5), math.radians(10.0))
    msgs = [pynmea2.parse(line.strip(), check=True) for line in lines]
    assert [m.sentence_type for m in msgs] == ["HDT", "ROT", "RSA"] and all(line.endswith("\r\n") for line in lines)
    assert float(msgs[0].heading) == pytest.approx(123.4)
    assert float(msgs[1].rate_of_turn) == pytest.approx(-30.0)        # degrees per minute, - = to port
    assert float(msgs[2].rsa_starboard) == pytest.approx(10.0)
    assert [pynmea2.parse(x.strip()).sentence_type for x in reply_sentences(0.5, None, math.nan)] == ["HDT"]


# canboat's analyzerjs (npm @canboat/canboatjs) decodes these frames as: 129284 Navigation Data, true,
# rhumbline, bearing origin->destination 1 rad, origin 1, destination 2, 38.81 N 122.01 W; 129285
# Route/WP Information, nItems 2, forward, list [{WP ID 1, 38.8, -122}, {WP ID 2, 38.81, -122.01}]
CANBOAT_129284 = ["0022FFFFFFFFFF7C", "01FFFFFFFFFFFF10", "0227FFFF01000000", "0302000000A0EF21", "041760C046B7FF7F"]
CANBOAT_129285 = ["0024000002000000", "010000E00201FF01", "0200020100692017", "03004748B7020002",
                  "0401A0EF211760C0", "0546B7FFFFFFFFFF"]


def test_nmea2000_leg_through_the_dbc_as_canboat_reads_it():
    profile = CanProfile.load("default")
    nav = profile.encode({"nav_origin_wp": 1, "nav_destination_wp": 2, "nav_destination_lat": 38.81,
                          "nav_destination_lon": -122.01, "nav_bearing_origin_to_destination": 1.0}, 0x30)
    route = profile.encode({"route_wp0_id": 1, "route_wp0_lat": 38.8, "route_wp0_lon": -122.0,
                            "route_wp1_id": 2, "route_wp1_lat": 38.81, "route_wp1_lon": -122.01}, 0x30)
    assert [f.data.hex().upper() for f in nav] == CANBOAT_129284
    assert [f.data.hex().upper() for f in route] == CANBOAT_129285
    assert {f.arbitration_id for f in nav} == {0x0DF90430} and {f.arbitration_id for f in route} == {0x19F90530}
    origin = GeoOrigin(38.805, -122.005)
    p = PlotterInput()
    decoded = [profile.decode_frame(f) for f in route + nav]
    route_values, nav_values = decoded[len(route) - 1], decoded[-1]
    assert route_values.message == "RouteWpInformation" and nav_values.message == "NavigationData"
    assert p.feed_n2k(route_values.message, route_values.values, 1.0) is None     # the waypoint list
    leg = p.feed_n2k(nav_values.message, nav_values.values, 1.0, to_geodetic(0.0, 0.0, origin))
    assert leg.origin_from == "waypoint" and leg.origin == pytest.approx((38.8, -122.0))
    assert leg.destination == pytest.approx((38.81, -122.01)) and (leg.origin_id, leg.destination_id) == ("1", "2")
    xte = profile.decode_frame(profile.encode({"xte": -12.5}, 0x30)[0])
    assert p.feed_n2k(xte.message, xte.values, 2.0) is None and p.xte_m == pytest.approx(-12.5)
    assert p.stats["n2k_plotter_129284"] == 1 and p.stats["n2k_plotter_129285"] == 1 and p.leg_t == 1.0
    # a 129285 of another length (a route with names) is not the subset: counted, not misread
    other = profile.encode({"route_wp0_id": 1}, 0x30)
    data = b"".join(bytes(f.data[1:]) for f in other)[1:37] + b"AB"
    from hil.wire.codecs import nmea2000 as n2k

    frames = [type(other[0])(arbitration_id=0x19F90530, is_extended_id=True, data=c)
              for c in n2k.fast_packet_frames(data, 3)]
    before = profile.stats["wrong_length"]
    assert all(profile.decode_frame(f) is None for f in frames) and profile.stats["wrong_length"] == before + 1


def test_the_plotter_source_is_the_only_one_believed_when_configured():
    policy = source_policy_from_table({"plotter": 0x30})
    values = {"nav_destination_lat": 38.81, "nav_destination_lon": -122.01, "nav_destination_wp": 2.0}
    assert policy.screen(0x30, values).values == values
    other = policy.screen(0x31, values)
    assert other.values == {} and set(other.refused) == {("plotter", "source")}
    assert source_policy_from_table({}).screen(0x31, values).values == values   # none configured: any


def test_a_silent_plotter_alerts_then_falls_back_to_heading_and_never_returns_to_nav():
    ap = Autopilot(config(plotter_timeout_s=5.0, plotter_fallback_s=10.0))
    for k in range(5):
        ap.step(meas(0.1 * k, 7.0 * 0.1 * k, 0.0, 0.0))
    assert not ap.set_mode(NAV).accepted                      # no leg yet
    assert ap.set_leg((0.0, 0.0), (0.0, 2000.0), 0.4).accepted
    assert ap.set_mode(NAV).accepted and ap.mode == NAV
    assert ap.set_leg((0.0, 0.0), (0.0, 2000.0), 0.4).text == "Leg refreshed"
    events, alerts = [], []
    t = 0.5
    while t < 14.0:
        sp = ap.step(meas(t, 0.0, 7.0 * t, 90.0))
        if t < 3.0:
            ap.set_leg((0.0, 0.0), (0.0, 2000.0), t)          # the plotter talks until t = 3
        events += sp.mode_events
        alerts += [(sp.t, a.id, a.state) for a in sp.alerts]
        t = round(t + 0.1, 6)
    assert alerts == [(pytest.approx(7.9), "plotter_lost", "active_unacknowledged")]    # last leg at 2.9, + 5 s
    (fb,) = [e for e in events if e.changed and e.cause != "operator"]
    assert (fb.previous, fb.mode, fb.cause) == (NAV, HEADING, "plotter_lost") and fb.t == pytest.approx(12.9)
    assert not ap.set_mode(NAV).accepted                      # the leg is stale: NAV refused
    ap.set_leg((0.0, 0.0), (0.0, 2000.0), 14.0)               # the plotter is back ...
    sp = ap.step(meas(14.1, 0.0, 7.0 * 14.1, 90.0))
    assert sp.mode == HEADING and [a.state for a in sp.alerts] == ["rectified_unacknowledged"]   # ... no silent return
    assert ap.set_mode(NAV).accepted and ap.mode == NAV      # the operator re-engages


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_link_reads_udp_lines_and_answers_the_sender():
    port = free_udp_port()
    link = PlotterLink(f"udpin:127.0.0.1:{port}")
    plotter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plotter.bind(("127.0.0.1", 0))
    plotter.settimeout(2.0)
    try:
        link.send(["$APHDT,1.0,T*00\r\n"])                     # nobody has spoken: nowhere to go
        assert link.stats["nmea0183_sent"] == 0
        sentence = rmb("001", "002", *geo(1000.0, 0.0))
        plotter.sendto((sentence + "\r\n" + apb("002") + "\r\n").encode(), ("127.0.0.1", port))
        end = time.monotonic() + 2.0
        lines = []
        while len(lines) < 2 and time.monotonic() < end:
            lines += link.read()
            time.sleep(0.01)
        assert [line.decode() for line in lines] == [sentence, apb("002")]
        link.send(reply_sentences(1.0, 0.0, 0.0))
        data, _ = plotter.recvfrom(4096)
        assert [pynmea2.parse(x, check=True).sentence_type for x in data.decode().split()] == ["HDT", "ROT", "RSA"]
    finally:
        plotter.close()
        link.close()


def test_the_link_connects_to_a_tcp_plotter_and_reconnects_when_it_drops():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    server.settimeout(2.0)
    link = PlotterLink(f"tcp:127.0.0.1:{server.getsockname()[1]}", retry_s=0.05)
    try:
        def lines_until(n, wait_s=2.0):
            got, end = [], time.monotonic() + wait_s
            while len(got) < n and time.monotonic() < end:
                got += link.read()
                time.sleep(0.01)
            return got

        conn, _ = server.accept()
        conn.sendall(b"$ECAPB,A,A,0.0")                      # half a sentence waits for its end
        assert lines_until(1, 0.2) == []
        conn.sendall(b"2,R,N,V,V,45.0,T,002,45.0,T,45.0,T*XX\r\n")
        assert lines_until(1) == [b"$ECAPB,A,A,0.02,R,N,V,V,45.0,T,002,45.0,T,45.0,T*XX"]
        link.send(reply_sentences(0.0, None, None))
        conn.settimeout(2.0)
        assert conn.recv(100).startswith(b"$APHDT,0.0,T*")
        conn.close()                                           # the plotter drops the connection
        server.setblocking(False)
        conn2, end = None, time.monotonic() + 2.0
        while conn2 is None and time.monotonic() < end:        # ... and the link comes back
            link.read()
            try:
                conn2, _ = server.accept()
            except BlockingIOError:
                time.sleep(0.01)
        conn2.setblocking(True)
        conn2.sendall(b"$GPXTE,A,A,0.05,L,N*41\r\n")
        assert lines_until(1) == [b"$GPXTE,A,A,0.05,L,N*41"]
        assert link.stats["nmea0183_connects"] == 2 and link.stats["nmea0183_disconnects"] == 1
        conn2.close()
    finally:
        link.close()
        server.close()


def test_the_autopilot_process_takes_a_leg_from_an_nmea2000_plotter_on_the_bus_from_its_source_only():
    """The service's receive path on a real bus (python-can udp_multicast): 129285 and 129284 from the
    configured plotter give the core its leg; the same from another device are refused and counted."""
    import dataclasses

    from hil.testing import BusProbe, private_bus_spec

    from autopilot.service import AutopilotService, ServiceOptions

    bus = private_bus_spec("udp_multicast")
    cfg = dataclasses.replace(config(), sources=source_policy_from_table({"plotter": 0x30}))
    service = AutopilotService(cfg, ServiceOptions(mode="lockstep", bus=bus,
                                                   mavlink_url=f"udpout:127.0.0.1:{free_udp_port()}"))
    service.open()
    origin, dest = geo(500.0, 0.0), geo(500.0, 2000.0)
    route = {"route_wp0_id": 7, "route_wp0_lat": origin[0], "route_wp0_lon": origin[1],
             "route_wp1_id": 8, "route_wp1_lat": dest[0], "route_wp1_lon": dest[1]}
    nav = {"nav_origin_wp": 7, "nav_destination_wp": 8, "nav_destination_lat": dest[0],
           "nav_destination_lon": dest[1]}
    try:
        with BusProbe(bus) as probe:
            def settle(key, n):
                end = time.monotonic() + 3.0
                while service.stats[key] < n and time.monotonic() < end:
                    service.drain(0.05)

            probe.send(route, source=0x31)
            probe.send(nav, source=0x31)                       # not the plotter: refused
            settle("refused_plotter_source", 11)                # counted per value: 6 of 129285, 5 of 129284
            service.poll_plotter(1.0)
            assert service.autopilot.leg is None and service.stats["refused_plotter_source"] == 11
            probe.send(route, source=0x30)
            probe.send(nav, source=0x30)
            settle("n2k_plotter_129284", 1)
            service.poll_plotter(2.0)
    finally:
        service.close()
    (o_n, o_e), (d_n, d_e) = service.autopilot.leg
    assert (o_n, o_e) == pytest.approx((500.0, 0.0), abs=0.05) and (d_n, d_e) == pytest.approx((500.0, 2000.0), abs=0.05)
    assert service.autopilot.leg_t == 2.0 and service.plotter.leg.origin_from == "waypoint"
