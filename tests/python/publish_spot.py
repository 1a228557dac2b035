"""Publish a JSON spot announcement on Zenoh, as a tool in another language would.

Usage: python3 publish_spot.py ENDPOINT VALID_FROM_NS VALID_UNTIL_NS

Needs the eclipse-zenoh package (pip install eclipse-zenoh==1.10.2). Publishes spot `py1` of
owner `a` every 0.2 s for 4 s, as an owner does: on its SPEC key, and on the key of the ground
cell that holds its centre, which is what agents listen to (cells of 20 m, named
`e<floor(east / 20)>n<floor(north / 20)>`; see `protocol/src/area.rs`). With it, owner `a`'s
`devices` message: where its Wi-Wi master sits, which a visitor ranging against it needs.
"""

import json
import math
import sys
import time

import zenoh


def main() -> None:
    endpoint, valid_from, valid_until = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    spot = {
        "version": 2,
        "owner": "a",
        "spot": "py1",
        "epoch": 1,
        "beam_origin": {"east": 0.0, "north": 0.0, "up": 50.0},
        "centre": {"east": 0.0, "north": 5.0, "up": 55.0},
        "half_width_m": 0.9,
        "half_depth_m": 1.0,
        "valid_from": valid_from,
        "valid_until": valid_until,
        "withdrawn": False,
        # The beam rides on `a`, its transmitter at the body centre (None: fixed in the frame).
        "transmitter_offset": {"east": 0.0, "north": 0.0, "up": 0.0},
    }
    devices = {
        "version": 1,
        "uav": "a",
        "master": {"forward": 0.0, "left": 0.0, "up": -0.1},
        "slaves": [],
    }
    centre = spot["centre"]
    cell = f"e{math.floor(centre['east'] / 20)}n{math.floor(centre['north'] / 20)}"
    with zenoh.open(conf) as session:
        for _ in range(20):
            for key in ("swarm/a/spot/py1", f"swarm/@area/{cell}/a/py1"):
                session.put(key, json.dumps(spot), encoding=zenoh.Encoding.APPLICATION_JSON)
            session.put("swarm/a/devices", json.dumps(devices), encoding=zenoh.Encoding.APPLICATION_JSON)
            time.sleep(0.2)


if __name__ == "__main__":
    main()
