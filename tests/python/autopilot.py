"""A MAVLink 2 autopilot played by pymavlink, for tests/tests/mavlink_autopilot.rs.

It streams a known straight flight to an agent over UDP (GLOBAL_POSITION_INT,
ATTITUDE_QUATERNION, GPS_RAW_INT with an RTK fixed solution, SYSTEM_TIME), answers the agent's
TIMESYNC requests from its boot clock, and writes the four Wi-Wi devices' reports of the same
flight as $WIWI lines to a pseudo-terminal, which the agent reads as its serial port. Before the
flight it sends frames the agent must count and skip: garbage, corrupt frames, a truncated
datagram and, with a key, unsigned frames and frames signed with another key.

Usage: autopilot.py --port PORT --pty-dir DIR --out RESULTS.json [--key HEX]

It listens on 127.0.0.1:PORT (the agent connects with `udpout:`), makes one pseudo-terminal per
device linked as DIR/wiwi-<device>, prints READY, and starts the flight when the agent's first
frame arrives. At the end it writes a JSON file with the truth
(every pose sent, on the common clock), the frames it sent that must be rejected, the time of
the last Wi-Wi report, and every SET_POSITION_TARGET_LOCAL_NED it received.
"""

import argparse
import json
import math
import os
import select
import time
import tty

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
mavlink = mavutil.mavlink

# The swarm's origin and the geometry of the pass (ENU, m): the owner hovers at the origin's
# point, the visitor flies east along north = 5 m, 5 m higher, facing east.
ORIGIN = (35.0, 139.0, 50.0)
EARTH_RADIUS_M = 6_371_008.8
START_EAST_M, NORTH_M, UP_M = -20.0, 5.0, 5.0
SPEED_M_S = 2.0
WAVELENGTH_M = 299_792_458.0 / 920.0e6
# Forward, left of the four devices, as in the agent's configuration.
DEVICES = {"fl": (0.3, 0.3), "fr": (0.3, -0.3), "rr": (-0.3, -0.3), "rl": (-0.3, 0.3)}
# The owner is on the visitor's right; a reference footprint would rank FR first. These RSSIs
# rank RL first: the footprint deviates, and the correction must stop at its limit.
RSSI_DBM = {"fl": -60.0, "fr": -62.0, "rr": -64.0, "rl": -50.0}

POSE_PERIOD_S = 0.05
WIWI_PERIOD_S = 0.05
FLIGHT_S = 7.0
WIWI_UNTIL_S = 5.0
BOOT_AGE_S = 100.0


def to_geodetic(east, north, up):
    """The inverse of the agent's equirectangular ENU (ultraspot_protocol::geo)."""
    lat0 = math.radians(ORIGIN[0])
    lat = ORIGIN[0] + math.degrees(north / EARTH_RADIUS_M)
    lon = ORIGIN[1] + math.degrees(east / (EARTH_RADIUS_M * math.cos(lat0)))
    return lat, lon, ORIGIN[2] + up


def wiwi_line(device, seq, t_ns, phase, rssi):
    body = f"WIWI,{device},{seq},{t_ns},{phase:.6f},{rssi:.1f}"
    checksum = 0
    for byte in body.encode():
        checksum ^= byte
    return f"${body}*{checksum:02X}\r\n".encode()


def wrap(phase):
    wrapped = math.fmod(phase + math.pi, 2 * math.pi)
    if wrapped <= 0:
        wrapped += 2 * math.pi
    return wrapped - math.pi


def corrupt(frame):
    """The frame with one payload byte flipped, such that no byte after the marker is a frame
    marker: the agent's framer then sees exactly one malformed candidate and nothing else."""
    for flip in range(1, 256):
        bad = bytearray(frame)
        bad[12] ^= flip
        if not any(b in (0xFD, 0xFE) for b in bad[1:]):
            return bytes(bad)
    raise SystemExit("no corruption keeps the frame free of markers")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--pty-dir", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--key")
    args = parser.parse_args()

    ptys = {}
    for device in DEVICES:
        master, slave = os.openpty()
        # Raw, so the line discipline neither echoes nor edits; non-blocking, so that reports
        # the agent does not read are dropped as a real device's would be.
        tty.setraw(slave)
        os.set_blocking(master, False)
        os.symlink(os.ttyname(slave), os.path.join(args.pty_dir, f"wiwi-{device}"))
        ptys[device] = (master, slave)

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{args.port}", source_system=1, source_component=1)
    if args.key:
        conn.setup_signing(bytes.fromhex(args.key), sign_outgoing=True, link_id=0)
    boot_ns = time.time_ns() - int(BOOT_AGE_S * 1e9)
    print("READY", flush=True)
    if conn.recv_match(blocking=True, timeout=30) is None:
        raise SystemExit("the agent never sent a frame")

    def boot_ms(t_ns):
        return (t_ns - boot_ns) // 1_000_000

    hello = b"hello, not mavlink\r\n"
    # The framer counts as garbage every byte before a frame marker: the text, and each
    # corrupt frame after its marker (its retry starts at the second byte).
    rejected = {"malformed": 0, "truncated": 0, "unsigned": 0, "bad_signatures": 0, "garbage_bytes": len(hello)}
    # Frames that must be rejected, one per datagram. Another MAVLink instance encodes them,
    # so the connection's own sequence and signing state stay untouched.
    raw = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    conn.write(hello)
    for _ in range(3):
        bad = corrupt(heartbeat.pack(raw))
        conn.write(bad)
        rejected["malformed"] += 1
        rejected["garbage_bytes"] += len(bad) - 1
    conn.write(heartbeat.pack(raw)[:10])
    rejected["truncated"] += 1
    if args.key:
        for _ in range(2):
            conn.write(heartbeat.pack(raw))
            rejected["unsigned"] += 1
        other = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        other.signing.secret_key = bytes(32)
        other.signing.sign_outgoing = True
        other.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        for _ in range(2):
            conn.write(heartbeat.pack(other))
            rejected["bad_signatures"] += 1

    truth, setpoints = [], []
    start_ns = time.time_ns()
    next_pose, next_wiwi, next_second = start_ns, start_ns, start_ns
    seq, last_wiwi_ns = 0, None
    # Attitude: ENU yaw 0 (east) is NED yaw 90°.
    q = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    end_ns = start_ns + int(FLIGHT_S * 1e9)
    while True:
        now = time.time_ns()
        if now >= end_ns:
            break
        due = min(next_pose, next_wiwi, next_second)
        readable, _, _ = select.select([conn.port], [], [], max(0.0, (due - now) / 1e9))
        if readable:
            # Stamp the arrival before parsing, as an autopilot's driver does: Python's parse
            # time would otherwise make the TIMESYNC exchange lopsided.
            arrival_ns = time.time_ns()
            while True:
                msg = conn.recv_msg()
                if msg is None:
                    break
                kind = msg.get_type()
                if kind == "TIMESYNC" and msg.tc1 == 0:
                    tc1 = arrival_ns - boot_ns
                    conn.mav.timesync_send(tc1, msg.ts1)
                elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                    setpoints.append(
                        {"received_ns": time.time_ns(), "vx": msg.vx, "vy": msg.vy, "vz": msg.vz,
                         "yaw": msg.yaw, "type_mask": msg.type_mask, "time_boot_ms": msg.time_boot_ms}
                    )
            continue
        now = time.time_ns()
        if now >= next_second:
            conn.mav.heartbeat_send(2, 12, 0, 0, 4)
            t = time.time_ns()
            conn.mav.system_time_send(t // 1000, boot_ms(t))
            next_second += 1_000_000_000
        if now >= next_pose:
            ms = boot_ms(now)
            t_ns = boot_ns + ms * 1_000_000
            east = START_EAST_M + SPEED_M_S * (t_ns - start_ns) / 1e9
            lat, lon, alt = to_geodetic(east, NORTH_M, UP_M)
            conn.mav.attitude_quaternion_send(ms, *q, 0.0, 0.0, 0.0)
            fix = mavlink.GPS_FIX_TYPE_RTK_FIXED
            conn.mav.gps_raw_int_send(0, fix, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 10, 10, 200, 9000, 20)
            conn.mav.global_position_int_send(
                ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), round(UP_M * 1000),
                0, round(SPEED_M_S * 100), 0, 9000,
            )
            truth.append({"t_ns": t_ns, "east": east, "north": NORTH_M, "up": UP_M})
            next_pose += int(POSE_PERIOD_S * 1e9)
        if now >= next_wiwi:
            if now - start_ns < WIWI_UNTIL_S * 1e9:
                east = START_EAST_M + SPEED_M_S * (now - start_ns) / 1e9
                for device, (forward, left) in DEVICES.items():
                    # Facing east: forward is east, left is north.
                    d = math.dist((east + forward, NORTH_M + left, UP_M), (0.0, 0.0, 0.0))
                    phase = wrap(-2 * math.pi * d / WAVELENGTH_M)
                    try:
                        os.write(ptys[device][0], wiwi_line(device, seq, now, phase, RSSI_DBM[device]))
                    except BlockingIOError:
                        pass
                last_wiwi_ns = now
                seq += 1
            next_wiwi += int(WIWI_PERIOD_S * 1e9)

    with open(args.out, "w") as out:
        json.dump({"truth": truth, "rejected": rejected, "last_wiwi_ns": last_wiwi_ns, "setpoints": setpoints}, out)
    for master, slave in ptys.values():
        os.close(master)
        os.close(slave)


if __name__ == "__main__":
    main()
