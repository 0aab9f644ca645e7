"""The bench's NMEA 2000 / J1939 source addresses: the default address of each device the plant plays
and of the autopilot (docs/protocol.md, "Device map"). Plain numbers, importable without the codecs
(`hil run` writes the autopilot's ``[sources]`` before its programs start); `hil.wire.node` has them
under the same names, with the devices they belong to."""

PLANT_ADDRESS = 0x10       # the plant's own device: the steering gear (rudder angle feedback, 127245)
GYRO_ADDRESS = 0x12        # the heading sensor (gyro): 127250 true heading, 127251 rate of turn
COMPASS_ADDRESS = 0x13     # the optional magnetic compass: 127250 magnetic, with deviation and variation
GNSS_ADDRESS = 0x14        # the GNSS receiver: 129025 position, 129026 COG & SOG
AUTOPILOT_ADDRESS = 0x20   # the autopilot's address (the plant accepts orders from it only)
ENGINE_ADDRESS = 0x00      # the plant's J1939 engine controller (J1939's preferred address of engine #1),
#                            where the autopilot's TSC1 speed orders go; it answers with EEC1 (and 127488 where a profile maps it)
