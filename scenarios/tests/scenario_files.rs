//! Scenario files: the shipped ones load, broken ones say which field is wrong.

use std::path::Path;

use ultraspot_scenarios::evaluation::EvalConfig;
use ultraspot_scenarios::{Scenario, ScenarioError};
use ultraspot_sim::agents::node_settings;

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
    load_valid();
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
        "hover-flyby-rtk-lost",
        "counter-flyby-rtk-lost",
        "hover-flyby-gnss-only",
        "counter-flyby-gnss-only",
        "hover-flyby-rtk-lost-gnss-heading",
        "counter-flyby-rtk-lost-gnss-heading",
        "hover-flyby-gnss-only-gnss-heading",
        "counter-flyby-gnss-only-gnss-heading",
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
    // `run --speeds 2,3` replaces the grid's speeds and keeps its three altitudes; a speed of
    // 0 is refused as the file's own sweep would be.
    let two = grid.clone().with_sweep_speeds(vec![2.0, 3.0], "--speeds").unwrap_or_else(|e| panic!("{e}"));
    let labels: Vec<String> = two.variants().into_iter().map(|v| v.label).collect();
    assert_eq!(
        labels,
        ["2m_s-alt50m", "3m_s-alt50m", "2m_s-alt75m", "3m_s-alt75m", "2m_s-alt100m", "3m_s-alt100m"]
    );
    let zero = grid.with_sweep_speeds(vec![1.0, 0.0], "--speeds").map(|_| ()).unwrap_err().to_string();
    assert_eq!(zero, "--speeds: field `sweep.speeds_m_s` must list positive speeds, m/s");
}

#[test]
fn the_agent_table_is_every_agents_and_is_checked_as_its_agent_toml_would_be() {
    let text = format!("{VALID}\n[agent.estimation.fusion]\nattitude_heading_deg = 0.5\n");
    let scenario = Scenario::parse(&text, "agent.toml").unwrap_or_else(|e| panic!("{e}"));
    for uav in &scenario.uavs {
        let settings = node_settings(&scenario, &uav.id).unwrap_or_else(|| panic!("{}", uav.id));
        assert_eq!(settings.estimation.fusion.attitude_heading_deg, 0.5, "{}", uav.id);
        assert_eq!(settings.estimation.fusion.attitude_tilt_deg, 0.5, "the rest at the agent's defaults");
    }
    // The offline estimators are set up as the agents are.
    let heading = EvalConfig::of(&scenario).estimators.fusion.attitude_heading_sigma_rad;
    assert!((heading - 0.5_f64.to_radians()).abs() < 1e-15, "{heading} rad");
    assert_eq!(EvalConfig::of(&load_valid()).estimators, EvalConfig::default().estimators);
    let zero = Scenario::parse(&text.replace("= 0.5\n", "= 0.0\n"), "agent.toml").map(|_| ()).unwrap_err();
    assert_eq!(
        zero.to_string(),
        "agent.toml: field `agent.estimation.fusion.attitude_heading_deg` must be > 0 and ≤ 30°"
    );
}

/// The shipped scenario files `derived` and `base` as TOML tables, without their name and
/// description: what must be the same when one is the other but for a setting.
fn unnamed_tables(derived: &str, base: &str) -> (toml::Table, toml::Table) {
    let table = |name: &str| -> toml::Table {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("files").join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{name}: {e}"));
        for key in ["name", "description"] {
            table.remove(key);
        }
        table
    };
    (table(derived), table(base))
}

/// Removes `key` from the `[sensors]` table of `scenario`, and returns it.
fn take_sensor(scenario: &mut toml::Table, key: &str) -> Option<toml::Value> {
    scenario.get_mut("sensors")?.as_table_mut()?.remove(key)
}

fn load_valid() -> Scenario {
    Scenario::parse(VALID, "valid.toml").unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_gnss_heading_files_are_their_outage_files_but_for_the_heading() {
    // The world's heading error and what the agents are told of it move together: nothing
    // else differs, so the two files' accuracy is what the heading is worth.
    for base in
        ["hover-flyby-rtk-lost", "counter-flyby-rtk-lost", "hover-flyby-gnss-only", "counter-flyby-gnss-only"]
    {
        let name = format!("{base}-gnss-heading");
        let (mut derived, original) = unnamed_tables(&name, base);
        let world = take_sensor(&mut derived, "attitude_heading_deg").and_then(|v| v.as_float());
        let agent = derived
            .remove("agent")
            .and_then(|a| a.get("estimation")?.get("fusion")?.get("attitude_heading_deg")?.as_float());
        assert_eq!(
            (world, agent),
            (Some(0.5), Some(0.5)),
            "{name}: the world's heading error and the agents'"
        );
        assert_eq!(derived, original, "{name} is {base} but for the heading");
    }
}

#[test]
fn the_rtk_outage_files_are_their_fly_bys_but_for_the_outage() {
    // So that their accuracy is comparable with the fly-by's: same world, same channel, same
    // seeds; only the name, description and `[[sensors.rtk_outage]]` differ.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("files");
    for (base, from_s) in [("hover-flyby", 8.0), ("counter-flyby", 8.0)] {
        for (kind, lost_at) in [("rtk-lost", from_s), ("gnss-only", 0.0)] {
            let name = format!("{base}-{kind}");
            let (mut derived, original) = unnamed_tables(&name, base);
            let outage =
                take_sensor(&mut derived, "rtk_outage").unwrap_or_else(|| panic!("{name} has no outage"));
            if derived.get("sensors").and_then(|s| s.as_table()).is_some_and(|s| s.is_empty()) {
                derived.remove("sensors");
            }
            assert_eq!(derived, original, "{name} is {base} but for the outage");
            let from = outage
                .as_array()
                .and_then(|a| a.first())
                .and_then(|o| o.get("from_s"))
                .and_then(|v| v.as_float());
            assert_eq!(from, Some(lost_at), "{name}'s outage starts at {lost_at} s");
            let scenario =
                Scenario::load(&dir.join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(scenario.sensors.rtk_outages.len(), 1);
        }
    }
}
