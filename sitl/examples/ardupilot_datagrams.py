"""How the reference ArduCopter SITL frames MAVLink over UDP: frames per
datagram and datagram sizes, with its streams requested as a ground station
does (SET_MESSAGE_INTERVAL at the mavdock SITL's `streams_on` defaults, or
REQUEST_DATA_STREAM ALL at 10 Hz).

    .venv/bin/python sitl/examples/ardupilot_datagrams.py \
        ../shared/ardupilot/arducopter ../shared/ardupilot/copter.parm \
        SPEEDUP WALL_S interval|datastream INSTANCE

Starts one instance (`--serial0 udpclient:` to a socket of this script, in a
temporary directory, `-I INSTANCE`), counts from 40 simulated seconds on
(every stream flowing after the EKF origin), kills it at the end.
"""
import collections
import shutil
import socket
import subprocess
import sys
import tempfile
import time

from pymavlink.dialects.v20 import ardupilotmega as mav

bin_, parm, speedup, wall_s, mode, inst = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), sys.argv[5], int(sys.argv[6])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.settimeout(0.05)
port = sock.getsockname()[1]
d = tempfile.mkdtemp(prefix="apframes")
child = subprocess.Popen([bin_, "--model", "+", "--speedup", str(speedup), f"-I{inst}", "--sysid", "1", "-w",
                          "--home", "47.3977420,8.5461248,488,0", "--defaults", parm,
                          "--serial0", f"udpclient:127.0.0.1:{port}"], cwd=d,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
out = mav.MAVLink(None, srcSystem=255, srcComponent=190)
out.robust_parsing = True
# The SITL's streams_on defaults (sitl/src/streams.rs) at telemetry 10 Hz.
RATES = {0: 1, 1: 10, 2: 1, 24: 10, 30: 4, 32: 10, 33: 10, 42: 1, 74: 10, 242: 1, 245: 1}

def frames_of(b):
    """(frames, msg ids, bytes left over that are not whole frames)"""
    i, ids = 0, []
    while i < len(b):
        if b[i] == 0xFD and i + 10 <= len(b):
            n = 12 + b[i + 1] + (13 if b[i + 2] & 1 else 0)
            mid = b[i + 7] | b[i + 8] << 8 | b[i + 9] << 16
        elif b[i] == 0xFE and i + 6 <= len(b):
            n = 8 + b[i + 1]
            mid = b[i + 5]
        else:
            return len(ids), ids, len(b) - i
        if i + n > len(b):
            return len(ids), ids, len(b) - i
        ids.append(mid)
        i += n
    return len(ids), ids, 0

peer = None
per_dgram = collections.Counter()
sizes = []
partial = 0
first_ids = collections.Counter()
count_ids = collections.Counter()
t0 = time.time()
last_req = -10.0
last_hb = -10.0
measure_from = None
gap_us = []
last_t = None
while time.time() - t0 < wall_s:
    now = time.time() - t0
    try:
        b, a = sock.recvfrom(65536)
        peer = a
        if measure_from is not None:
            n, ids, left = frames_of(b)
            per_dgram[n] += 1
            sizes.append(len(b))
            partial += left > 0
            for m in ids:
                count_ids[m] += 1
    except socket.timeout:
        pass
    if peer is None:
        continue
    if now - last_hb > 1.0:
        sock.sendto(out.heartbeat_encode(6, 8, 0, 0, 4).pack(out), peer)
        last_hb = now
    if now - last_req > 3.0:
        if mode == "interval":
            for mid, hz in RATES.items():
                sock.sendto(out.command_long_encode(1, 1, 511, 0, mid, 1e6 / hz, 0, 0, 0, 0, 0).pack(out), peer)
        else:
            sock.sendto(out.request_data_stream_encode(1, 1, 0, 10, 1).pack(out), peer)
        last_req = now
    # Measure after the EKF origin (~20 s simulated) so every stream flows.
    if measure_from is None and now * speedup > 40:
        measure_from = now
child.kill()
child.wait()
shutil.rmtree(d, ignore_errors=True)
wall = time.time() - t0 - measure_from
tot = sum(per_dgram.values())
fr = sum(k * v for k, v in per_dgram.items())
sizes.sort()
print(f"speedup {speedup} mode {mode}: {tot} datagrams, {fr} frames in {wall:.1f} s wall ({wall*speedup:.0f} s sim)")
print(" frames/datagram:", dict(sorted(per_dgram.items())), f"mean {fr/tot:.2f}")
print(f" datagram bytes: min {sizes[0]} median {sizes[len(sizes)//2]} p90 {sizes[int(len(sizes)*.9)]} max {sizes[-1]}; datagrams with a partial frame: {partial}")
print(" frames per sim s by id:", {k: round(v / (wall * speedup), 1) for k, v in sorted(count_ids.items())})
print(f" datagrams per sim s: {tot/(wall*speedup):.1f}")
