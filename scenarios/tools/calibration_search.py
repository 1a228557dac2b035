"""Search antenna layouts and wind for a calibration of the paper baseline (scenarios/README.md).

Usage: python3 scenarios/tools/calibration_search.py [SEEDS]   (default 20)

Needs the release `ultraspot-scenario` binary (cargo build --release -p ultraspot-scenarios).
For every wind level x visitor device layout x master height it rewrites the shipped
hover-flyby.toml (scenario 1) and counter-flyby.toml (scenario 2), runs both, and prints the
median errors the calibration targets of issue 4 are about: the paper baseline's entry error in
scenario 1 (paper: 54 ms, so 27-108 ms) and exit error in scenario 2 (paper: 518 ms, so
259-1036 ms), and the fusion's entry error in both (at most 0.3 x the baseline's). `OK` marks a
configuration that meets all four.
"""

import itertools
import math
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TARGET = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
BINARY = os.path.join(TARGET, "release", "ultraspot-scenario")
FILES = {
    "s1": os.path.join(ROOT, "scenarios/files/hover-flyby.toml"),
    "s2": os.path.join(ROOT, "scenarios/files/counter-flyby.toml"),
}
# (horizontal, vertical) rms of the wind, m; "calibrated" is what the shipped files use.
WINDS = {"calm": (0.0, 0.0), "light": (0.02, 0.01), "calibrated": (0.05, 0.02)}
ROW = re.compile(r"\)\s+(paper|fusion|rtk|gnss)\s+\S+\s+([-\d.]+) / ([-\d.]+)\s+([-\d.]+) / ([-\d.]+)")


def square(up):
    """The shipped layout: four slaves under the arms of a 0.6 m square."""
    return [("w1", 0.3, 0.3, up), ("w2", -0.3, 0.3, up), ("w3", -0.3, -0.3, up), ("w4", 0.3, -0.3, up)]


def arms(angles_deg, radius, up):
    """Slaves at the ends of hexacopter arms (0 deg = forward, negative = right, the owner's side)."""
    return [
        (f"w{i + 1}", round(radius * math.cos(math.radians(a)), 3), round(radius * math.sin(math.radians(a)), 3), up)
        for i, a in enumerate(angles_deg)
    ]


def layouts():
    out = {f"square up {u}": square(u) for u in (-0.1, 0.0)}
    out.update({f"right pair 0.6 m up {u}": [("w3", -0.3, -0.3, u), ("w4", 0.3, -0.3, u)] for u in (-0.1, 0.0)})
    for radius, pair, up in itertools.product((0.3, 0.42), ((-30, -90), (-90, -150), (-30, -150)), (-0.1, 0.0)):
        out[f"arms {pair} r {radius} up {up}"] = arms(pair, radius, up)
    return out


def variant(path, wind, devices, master_up):
    text = open(path).read()
    text = re.sub(r"horizontal_rms_m = [0-9.]+", f"horizontal_rms_m = {wind[0]}", text)
    text = re.sub(r"vertical_rms_m = [0-9.]+", f"vertical_rms_m = {wind[1]}", text)
    text = text.replace("master = { forward = 0.0, left = 0.0, up = -0.1 }", f"master = {{ forward = 0.0, left = 0.0, up = {master_up} }}")
    head, tail = text[: text.index("[[uav.device]]")], text[text.index("[[spot]]") :]
    body = "".join(
        f'[[uav.device]]\nid = "{i}"\npeer = "a"\noffset = {{ forward = {f}, left = {l}, up = {u} }}\n' for i, f, l, u in devices
    )
    return head + body + "\n" + tail


def medians(text, seeds, work):
    path = os.path.join(work, "variant.toml")
    with open(path, "w") as f:
        f.write(text)
    run = subprocess.run([BINARY, "run", path, "--seeds", str(seeds), "--no-plots", "--out", os.path.join(work, "out")], capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"ultraspot-scenario failed:\n{run.stderr}")
    rows = {}
    for line in run.stdout.splitlines():
        m = ROW.search(line)
        if m:
            rows[m.group(1)] = {"entry": float(m.group(2)), "exit": float(m.group(4))}
    return rows


def main():
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    if not os.path.exists(BINARY):
        sys.exit(f"no {BINARY}: build it with cargo build --release -p ultraspot-scenarios")
    print(f"{seeds} seeds; median ms: S1 paper entry, S1 fusion entry, S1 rtk entry | S2 paper entry, S2 paper exit, S2 fusion entry")
    with tempfile.TemporaryDirectory() as work:
        for (wind_name, wind), (layout, devices), master_up in itertools.product(WINDS.items(), layouts().items(), (-0.1, 0.0)):
            s1 = medians(variant(FILES["s1"], wind, devices, master_up), seeds, work)
            s2 = medians(variant(FILES["s2"], wind, devices, master_up), seeds, work)
            p1, f1, r1 = s1["paper"]["entry"], s1["fusion"]["entry"], s1["rtk"]["entry"]
            p2, p2x, f2 = s2["paper"]["entry"], s2["paper"]["exit"], s2["fusion"]["entry"]
            ok = 27 <= p1 <= 108 and 259 <= p2x <= 1036 and f1 <= 0.3 * p1 and f2 <= 0.3 * p2
            print(
                f"{wind_name:10} {layout:30} master up {master_up:4}: {p1:6.0f} {f1:4.0f} {r1:4.0f} | {p2:5.0f} {p2x:5.0f} {f2:4.0f} {'OK' if ok else ''}",
                flush=True,
            )


if __name__ == "__main__":
    main()
