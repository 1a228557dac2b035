//! Small scenarios written out in full, so each test shows the world it runs in.

use ultraspot_scenarios::Scenario;

/// A calm two-UAV world: owner `a` with a master and spot `s1` at (0, 5, 5) m from it,
/// visitor `b` with the given devices. `a_route` and `b_route` are TOML route tables;
/// `extra` is appended at the top level (e.g. a `[channel]` table).
pub fn two_uavs(a_route: &str, b_route: &str, devices: &str, extra: &str) -> Scenario {
    let text = format!(
        r#"
name = "test"
origin = {{ lat_deg = 35.0, lon_deg = 139.0, alt_m = 0.0 }}
wind = {{ horizontal_rms_m = 0.0, vertical_rms_m = 0.0 }}
{extra}

[[uav]]
id = "a"
master = {{ forward = 0.0, left = 0.0, up = 0.0 }}
route = {a_route}

[[uav]]
id = "b"
route = {b_route}
{devices}

[[spot]]
id = "s1"
owner = "a"
centre = {{ east = 0.0, north = 5.0, up = 5.0 }}
half_width_m = 0.9
half_depth_m = 1.0
"#
    );
    match Scenario::parse(&text, "test.toml") {
        Ok(s) => s,
        Err(e) => panic!("test scenario does not parse: {e}"),
    }
}

/// One device `w1` locked to `a` at the given body offset, in TOML.
// Every test binary compiles this module; the truth tests need no device.
#[allow(dead_code)]
pub fn device(forward: f64, left: f64, up: f64) -> String {
    format!(
        "[[uav.device]]\nid = \"w1\"\npeer = \"a\"\noffset = {{ forward = {forward:?}, left = {left:?}, up = {up:?} }}\n"
    )
}
