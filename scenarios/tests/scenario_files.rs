//! Scenario files: the shipped ones load, broken ones say which field is wrong.

use std::path::Path;

use ultraspot_scenarios::{Scenario, ScenarioError};

const VALID: &str = r#"
name = "minimal"
origin = { lat_deg = 35.0, lon_deg = 139.0, alt_m = 0.0 }

[[uav]]
id = "a"
master = { forward = 0.0, left = 0.0, up = 0.0 }
route = { waypoints = [[0, 0, 50]] }

[[uav]]
id = "b"
route = { waypoints = [[-50, 5, 55], [50, 5, 55]], speed_m_s = 1.0 }
[[uav.device]]
id = "w1"
peer = "a"
offset = { forward = 0.3, left = 0.3, up = -0.1 }
"#;

/// Parses `VALID` with `from` replaced by `to`, which must fail.
#[track_caller]
fn broken(from: &str, to: &str) -> ScenarioError {
    assert!(VALID.contains(from), "the template has no {from:?}");
    match Scenario::parse(&VALID.replace(from, to), "broken.toml") {
        Ok(_) => panic!("accepted a scenario with {to:?}"),
        Err(e) => e,
    }
}

#[test]
fn the_template_itself_is_valid() {
    assert!(Scenario::parse(VALID, "minimal.toml").is_ok());
}

#[test]
fn a_value_of_the_wrong_type_names_its_field_and_line() {
    let err = broken("speed_m_s = 1.0", "speed_m_s = \"fast\"");
    let ScenarioError::Parse { field, line, .. } = &err else { panic!("{err}") };
    assert_eq!(field, "uav[1].route.speed_m_s");
    assert_eq!(*line, 12);
    assert!(err.to_string().starts_with("broken.toml:12:"), "{err}");
}

#[test]
fn a_missing_field_names_its_table() {
    let err = broken("peer = \"a\"\n", "");
    let ScenarioError::Parse { field, message, .. } = &err else { panic!("{err}") };
    assert_eq!(field, "uav[1].device[0]");
    assert!(message.contains("peer"), "{message}");
}

#[test]
fn an_unknown_field_is_refused() {
    let err = broken("speed_m_s = 1.0", "sped_m_s = 1.0");
    assert!(err.to_string().contains("sped_m_s"), "{err}");
}

#[test]
fn a_peer_without_a_master_names_the_peer_field() {
    let err = broken("peer = \"a\"", "peer = \"z\"");
    let ScenarioError::Invalid { field, .. } = &err else { panic!("{err}") };
    assert_eq!(field, "uav[1].device[0].peer");
}

#[test]
fn a_negative_speed_names_the_speed_field() {
    let err = broken("speed_m_s = 1.0", "speed_m_s = -1.0");
    let ScenarioError::Invalid { field, .. } = &err else { panic!("{err}") };
    assert_eq!(field, "uav[1].route.speed_m_s");
}

#[test]
fn every_shipped_scenario_loads_and_the_grid_has_twelve_variants() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("files");
    let names = [
        "hover-flyby",
        "counter-flyby",
        "hover-flyby-pair",
        "counter-flyby-pair",
        "three-ground-spots",
        "anechoic-turntable",
        "speed-altitude-grid",
    ];
    for name in names {
        let scenario = Scenario::load(&dir.join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(scenario.name, name);
    }
    let grid = Scenario::load(&dir.join("speed-altitude-grid.toml")).unwrap_or_else(|e| panic!("{e}"));
    let variants = grid.variants();
    assert_eq!(variants.len(), 12);
    let slow_high = variants
        .iter()
        .find(|v| v.label == "0.5m_s-alt100m")
        .unwrap_or_else(|| panic!("no 0.5 m/s at 100 m"));
    assert_eq!(slow_high.scenario.uavs[1].route.speed_m_s, 0.5);
    assert_eq!(slow_high.scenario.uavs[1].route.waypoints[0][2], 105.0);
}
