"""Interop check of a vehicle against MAVSDK (mavsdk-grpc 4.0.5 and its mavsdk_server).

Usage: interop_mavsdk.py MAVSDK_SERVER PORT [DEADLINE_S] [params]

Starts mavsdk_server (gRPC on a port it picks itself, `-p 0`, read from its
log) connected with `udpout://127.0.0.1:PORT`, then as a MAVSDK user would:
waits for `health.is_armable` and `health_all_ok`, checks `in_air` /
`landed_state` on the ground, uploads a mission with mission_raw (item 0 =
home, as ArduPilot numbers it), arms, takes off, starts the mission, sees
`in_air` and IN_AIR, waits for the mission to finish with a LAND and for
the vehicle to report ON_GROUND and disarm. Prints one `EVENT ...` line per
step (the Rust test reads them) and `OK` on success; exit 1 with `FAIL: why`.

With `params`: only the parameter download a MAVSDK user's
`param.get_all_params()` does (mavsdk_server 4.0.5 fetches with
PARAM_REQUEST_LIST; it has no MAVLink FTP parameter download), then prints
`EVENT params N SIM_SPEEDUP=V` (the count and one value) and `OK`.
"""
import asyncio
import math
import re
import subprocess
import sys
import threading
import time

import mavsdk_grpc as mavsdk
from mavsdk_grpc.mission_raw import MissionItem
from mavsdk_grpc.telemetry import LandedState

SERVER, PORT = sys.argv[1], sys.argv[2]
# PORT of a vehicle listening on 127.0.0.1, or a whole MAVSDK connection URL
# (udpin://… to compare against the reference ArduCopter, which sends first).
URL = PORT if "://" in PORT else f"udpout://127.0.0.1:{PORT}"
# Wall-clock bound on the whole script; the vehicle runs sped up.
DEADLINE_S = float(sys.argv[3]) if len(sys.argv) > 3 else 60.0
PARAMS_ONLY = len(sys.argv) > 4 and sys.argv[4] == "params"
T0 = time.monotonic()


def event(what):
    print(f"EVENT {time.monotonic() - T0:6.2f} {what}", flush=True)


class Failure(Exception):
    pass


def fail(why):
    raise Failure(why)


def start_server():
    """mavsdk_server picks a free gRPC port (-p 0) and logs it once the
    system is discovered; read it from its output."""
    proc = subprocess.Popen(
        [SERVER, "-p", "0", URL],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    found = {}
    ready = threading.Event()
    log = []

    def pump():
        for line in proc.stdout:
            log.append(line.rstrip())
            m = re.search(r"listen(?:ing)? on [^:]*:(\d+)", line)
            if m and "port" not in found:
                found["port"] = int(m.group(1))
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    if not ready.wait(20) or "port" not in found:
        proc.kill()
        proc.wait()
        fail("mavsdk_server did not report its gRPC port:\n" + "\n".join(log))
    return proc, found["port"], log


async def first(aiter, cond, what, timeout):
    """The first value of a MAVSDK stream with cond(value), within timeout (s)."""
    last = []

    async def run():
        async for x in aiter:
            last[:] = [x]
            if cond(x):
                return x
    try:
        return await asyncio.wait_for(run(), timeout)
    except asyncio.TimeoutError:
        fail(f"timed out waiting for {what}; last value: {[str(x) for x in last]}")


async def retry(what, call, timeout):
    """A MAVSDK action retried until it succeeds: ArduCopter may refuse arm
    and take-off for a while after the pre-arm checks pass."""
    end = time.monotonic() + timeout
    while True:
        try:
            return await call()
        except Exception as e:  # ActionError, MissionRawError: the ack's result
            if time.monotonic() > end:
                fail(f"{what}: {e}")
            await asyncio.sleep(0.2)


async def main(grpc_port):
    drone = mavsdk.System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await drone.connect()
    await first(drone.core.connection_state(), lambda s: s.is_connected, "connected", 10)
    event("connected")
    # ArduPilot streams nothing until asked and MAVSDK asks for nothing by
    # itself (seen with the reference ArduCopter too: health stays false).
    # A MAVSDK user with ArduPilot sets the rates; each is a
    # SET_MESSAGE_INTERVAL for the messages behind that telemetry.
    t = drone.telemetry
    for name, call in [("health", t.set_rate_health), ("position", t.set_rate_position),
                       ("in_air", t.set_rate_in_air), ("landed_state", t.set_rate_landed_state),
                       ("home", t.set_rate_home)]:
        await retry(f"set_rate_{name}", lambda call=call: call(5.0), 10)
    event("rates set")

    h = await first(drone.telemetry.health(), lambda h: h.is_armable, "health.is_armable", 30)
    event(f"armable global={h.is_global_position_ok} home={h.is_home_position_ok} local={h.is_local_position_ok}")
    await first(drone.telemetry.health_all_ok(), lambda ok: ok, "health_all_ok", 20)
    event("health_all_ok")
    ls = await first(drone.telemetry.landed_state(), lambda _s: True, "landed_state", 5)
    air = await first(drone.telemetry.in_air(), lambda _a: True, "in_air", 5)
    if ls != LandedState.ON_GROUND or air:
        fail(f"before take-off: landed_state {ls}, in_air {air}")
    event("on_ground")

    home = await first(drone.telemetry.home(), lambda p: p.latitude_deg != 0, "home", 10)
    lat0, lon0 = home.latitude_deg, home.longitude_deg
    dlat = 30.0 / 111_320.0  # 30 m north
    dlon = 30.0 / (111_320.0 * math.cos(math.radians(lat0)))

    def item(seq, cmd, lat, lon, alt, frame=3, p1=0.0):
        return MissionItem(seq, frame, cmd, 1 if seq == 0 else 0, 1, p1, 0.0, 0.0, float("nan") if cmd == 21 else 0.0,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt), 0)

    items = [
        item(0, 16, lat0, lon0, 0.0, frame=0),        # home
        item(1, 22, 0.0, 0.0, 10.0),                  # NAV_TAKEOFF 10 m
        item(2, 16, lat0 + dlat, lon0, 10.0),         # 30 m north
        item(3, 16, lat0 + dlat, lon0 + dlon, 10.0),  # then 30 m east
        item(4, 21, lat0 + dlat, lon0 + dlon, 0.0),   # NAV_LAND there
    ]
    # NAV_LAND's param4 (yaw) NaN is what QGC writes; ArduCopter takes it.
    await drone.mission_raw.upload_mission(items)
    down = await drone.mission_raw.download_mission()
    if len(down) != len(items) or any(
        (d.command, d.x, d.y) != (u.command, u.x, u.y) for d, u in zip(down[1:], items[1:])
    ):
        fail(f"downloaded mission differs: {down}")
    event(f"uploaded {len(items)}")

    await drone.action.set_takeoff_altitude(10.0)
    # Armable (pre-arm checks pass) comes before the EKF uses GPS: until then
    # ArduCopter refuses GUIDED ("requires position"), so the take-off
    # fails and the vehicle disarms itself. Arm and take off again.
    async def arm_and_take_off():
        await retry("arm", drone.action.arm, 5)
        try:
            await drone.action.takeoff()
        except Exception:
            await asyncio.sleep(0.3)
            raise
    await retry("arm and take off", arm_and_take_off, 40)
    event("armed, taking off")
    await first(drone.telemetry.in_air(), lambda a: a, "in_air true", 20)
    await first(drone.telemetry.landed_state(), lambda s: s == LandedState.IN_AIR, "IN_AIR", 20)
    event("in_air")
    await first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 5.0, "5 m up", 20)
    await drone.mission_raw.start_mission()
    event("mission started")

    await first(drone.mission_raw.mission_progress(), lambda p: p.current >= 4, "the LAND item", 40)
    event("landing item")
    await first(drone.telemetry.landed_state(), lambda s: s == LandedState.LANDING, "LANDING", 30)
    event("landing")
    await first(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, "ON_GROUND", 60)
    await first(drone.telemetry.in_air(), lambda a: not a, "in_air false", 10)
    await first(drone.telemetry.armed(), lambda a: not a, "disarmed", 20)
    p = await first(drone.telemetry.position(), lambda _p: True, "position", 5)
    north_m = (p.latitude_deg - lat0) * 111_320.0
    east_m = (p.longitude_deg - lon0) * 111_320.0 * math.cos(math.radians(lat0))
    event(f"landed north_m={north_m:.1f} east_m={east_m:.1f}")
    if abs(north_m - 30.0) > 3.0 or abs(east_m - 30.0) > 3.0:
        fail(f"landed at {north_m:.1f} m N, {east_m:.1f} m E, not at the LAND item (30, 30)")
    print("OK", flush=True)


async def main_params(grpc_port):
    drone = mavsdk.System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await drone.connect()
    await first(drone.core.connection_state(), lambda s: s.is_connected, "connected", 10)
    event("connected")
    t = time.monotonic()
    all_params = await drone.param.get_all_params()
    named = {p.name: p.value for p in all_params.int_params}
    named.update({p.name: p.value for p in all_params.float_params})
    n = len(named) + len(all_params.custom_params)
    if "SIM_SPEEDUP" not in named:
        fail(f"no SIM_SPEEDUP among {n} parameters: {sorted(named)[:20]}")
    event(f"params {n} SIM_SPEEDUP={named['SIM_SPEEDUP']:g} in {time.monotonic() - t:.1f} s")
    print("OK", flush=True)


try:
    proc, grpc_port, log = start_server()
except Failure as e:
    print(f"FAIL: {e}", flush=True)
    sys.exit(1)
code = 1
try:
    run = main_params if PARAMS_ONLY else main
    asyncio.run(asyncio.wait_for(run(grpc_port), DEADLINE_S))
    code = 0
except Failure as e:
    print(f"FAIL: {e}", flush=True)
except asyncio.TimeoutError:
    print("FAIL: script deadline", flush=True)
finally:
    # Stop the mavsdk_server this script started (by its handle).
    proc.kill()
    proc.wait()
    if code:
        print("mavsdk_server log (last 30 lines):\n" + "\n".join(log[-30:]), flush=True)
sys.exit(code)
