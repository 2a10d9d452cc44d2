"""Interop check of mavdock-sitl against pymavlink (an independent MAVLink peer).

Usage: interop_pymavlink.py PORT
Uploads a mission, downloads it back and compares, switches to GUIDED, arms,
takes off, starts the mission and waits until the vehicle has landed and
disarmed at the last item. Exits 0 and prints OK on success.
"""
import math
import sys
import time

from pymavlink import mavutil

PORT = int(sys.argv[1])
DEADLINE = time.time() + 60
mav = mavutil.mavlink
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{PORT}", source_system=255, source_component=190,
                               dialect="ardupilotmega")


def fail(why):
    print(f"FAIL: {why}", flush=True)
    sys.exit(1)


def wait(types, cond=lambda _m: True, timeout=10.0, what=None):
    end = min(time.time() + timeout, DEADLINE)
    while time.time() < end:
        msg = m.recv_match(type=types, blocking=True, timeout=0.2)
        if msg is not None and msg.get_srcSystem() == 1 and cond(msg):
            return msg
    fail(f"timed out waiting for {what or types}")


def command(cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = wait("COMMAND_ACK", lambda a: a.command == cmd, what=f"COMMAND_ACK {cmd}")
    if ack.result != mav.MAV_RESULT_ACCEPTED:
        fail(f"command {cmd} result {ack.result}")


# The vehicle answers whoever sends to it: introduce ourselves.
m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
hb = wait("HEARTBEAT")
if hb.type != mav.MAV_TYPE_QUADROTOR or hb.autopilot != mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
    fail(f"unexpected heartbeat {hb}")
fix = wait("GLOBAL_POSITION_INT", lambda p: p.lat != 0, what="GPS fix")
lat0, lon0 = fix.lat / 1e7, fix.lon / 1e7

# Mission: home, 6 m/s, two waypoints 30 m apart at 10 m, land at the last one.
dlat = 30.0 / 111_320.0
dlon = 30.0 / (111_320.0 * math.cos(math.radians(lat0)))
F = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
items = [
    (mav.MAV_CMD_NAV_WAYPOINT, F, [0, 0, 0, 0], lat0, lon0, 0.0),
    (mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_FRAME_MISSION, [1, 6, -1, 0], 0, 0, 0.0),
    (mav.MAV_CMD_NAV_WAYPOINT, F, [0, 0, 0, 0], lat0 + dlat, lon0, 10.0),
    (mav.MAV_CMD_NAV_WAYPOINT, F, [0, 0, 0, 0], lat0 + dlat, lon0 + dlon, 10.0),
    (mav.MAV_CMD_NAV_LAND, F, [0, 0, 0, 0], lat0 + dlat, lon0 + dlon, 0.0),
]


def to_int(deg, frame):
    return int(round(deg * 1e7)) if frame != mav.MAV_FRAME_MISSION else int(deg)


m.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
while True:
    msg = wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], what="mission request")
    if msg.get_type() == "MISSION_ACK":
        if msg.type != mav.MAV_MISSION_ACCEPTED:
            fail(f"upload refused: {msg.type}")
        break
    cmd, frame, p, lat, lon, alt = items[msg.seq]
    m.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, *p, to_int(lat, frame), to_int(lon, frame),
                                alt, mav.MAV_MISSION_TYPE_MISSION)

# Download and compare (item 0 is the vehicle's home).
m.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
count = wait("MISSION_COUNT").count
if count != len(items):
    fail(f"downloaded count {count} != {len(items)}")
for seq in range(1, count):
    m.mav.mission_request_int_send(1, 1, seq, mav.MAV_MISSION_TYPE_MISSION)
    it = wait("MISSION_ITEM_INT", lambda i, s=seq: i.seq == s)
    cmd, frame, p, lat, lon, alt = items[seq]
    got = (it.command, it.x, it.y, round(it.z, 3), [round(v, 3) for v in (it.param1, it.param2, it.param3, it.param4)])
    want = (cmd, to_int(lat, frame), to_int(lon, frame), round(alt, 3), [float(v) for v in p])
    if got != want:
        fail(f"item {seq}: downloaded {got}, uploaded {want}")
m.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)

# GUIDED, arm, take off to 10 m.
command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
wait("GLOBAL_POSITION_INT", lambda p: p.relative_alt > 9_500, timeout=20, what="take-off to 10 m")

# Fly the mission; it ends landed and disarmed at the last item.
command(mav.MAV_CMD_MISSION_START, 0, 0)
reached = set()
while True:
    msg = wait(["MISSION_ITEM_REACHED", "HEARTBEAT"], timeout=40, what="AUTO, then landing")
    if msg.get_type() == "MISSION_ITEM_REACHED":
        reached.add(msg.seq)
    elif msg.custom_mode == 3:
        if not (msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED):
            break
p = wait("GLOBAL_POSITION_INT")
north = (p.lat / 1e7 - lat0) * 111_320.0
east = (p.lon / 1e7 - lon0) * 111_320.0 * math.cos(math.radians(lat0))
if abs(north - 30.0) > 1.0 or abs(east - 30.0) > 1.0 or p.relative_alt > 200:
    fail(f"landed at north {north:.2f} east {east:.2f} alt {p.relative_alt} mm, expected (30, 30, 0)")
if not {1, 2, 3, 4} <= reached:
    fail(f"MISSION_ITEM_REACHED seen for {sorted(reached)}")
print("OK", flush=True)
