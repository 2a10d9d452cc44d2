"""MAVSDK's side of benches/mission_upload.rs.

Connects one MAVSDK System (its own mavsdk_server from mavsdk-grpc) to each
vehicle address given on the command line (udpout, so the SITL answers it
where it wrote from), prints "ready", then for every "upload N" line on
stdin uploads N items with mission_raw.upload_mission to all vehicles at
once and prints the wall time of the transfers alone, from the first
upload call to the last one returning, in seconds ("quit" ends). With
"upload N T", a transfer not done within T seconds, or failing, prints
"fail SECONDS WHY" instead (the lossy mode's bounded attempts).

The timed part is the same statistic the Rust side takes of mavdock: the
transfer itself, not server start-up or connection. Items are plain
waypoints at the vehicle's origin; item 0 is the home slot, as mavdock
uploads to an ArduPilot-like vehicle (so N = mission items + 1).
"""

import asyncio
import socket
import sys
import time

from mavsdk_grpc import System
from mavsdk_grpc.mission_raw import MissionItem


def free_port():
    # The gRPC port of each mavsdk_server: chosen by the OS, never fixed.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def items(n, lat_deg, lon_deg):
    out = []
    for seq in range(n):
        out.append(
            MissionItem(
                seq,
                6,  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                16,  # MAV_CMD_NAV_WAYPOINT
                1 if seq == 0 else 0,
                1,
                0.0,
                0.0,
                0.0,
                0.0,
                int((lat_deg + seq * 2e-6) * 1e7),
                int(lon_deg * 1e7),
                10.0,
                0,  # MISSION_TYPE_MISSION
            )
        )
    return out


async def connect(addr):
    drone = System(port=free_port())
    await drone.connect(system_address=f"udpout://{addr}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            return drone


async def main():
    lat_deg, lon_deg = float(sys.argv[1]), float(sys.argv[2])
    addrs = sys.argv[3:]
    drones = await asyncio.gather(*(connect(a) for a in addrs))
    print("ready", flush=True)
    loop = asyncio.get_running_loop()
    while True:
        line = (await loop.run_in_executor(None, sys.stdin.readline)).split()
        if not line or line[0] == "quit":
            break
        mission = items(int(line[1]), lat_deg, lon_deg)
        limit_s = float(line[2]) if len(line) > 2 else None
        t0 = time.perf_counter()
        try:
            await asyncio.wait_for(
                asyncio.gather(*(d.mission_raw.upload_mission(mission) for d in drones)),
                limit_s,
            )
        except Exception as e:  # a failed or timed-out transfer is a result
            # The first clause only (MAVSDK's message lists every item).
            why = " ".join((type(e).__name__ + " " + str(e).split(";")[0]).split())
            print(f"fail {time.perf_counter() - t0:.6f} {why}", flush=True)
            continue
        print(f"{time.perf_counter() - t0:.6f}", flush=True)
    for d in drones:
        d._stop_mavsdk_server()


if __name__ == "__main__":
    asyncio.run(main())
