//! `agent.toml`: the shipped examples load, broken files say which line and field are wrong,
//! command-line overrides win, and the Zenoh section becomes a `zenoh::Config`.

use std::path::{Path, PathBuf};

use ultraspot_agent::config::{AgentConfig, ConfigError, Overrides, SourceConfig, ZenohMode};
use ultraspot_agent::ranking::predict_pass;
use ultraspot_agent::route::Route;
use ultraspot_agent::security::keys::{self, KeySet};
use ultraspot_protocol::{CommonTime, Enu, EstimateMethod, Keys, UavId};
use ultraspot_sim::Scenario;

/// The shipped example pairs, under `configs/`.
const PAIRS: [&str; 2] = ["hover-flyby", "counter-flyby"];

fn example_of(pair: &str, name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs").join(pair).join(name)
}

fn example(name: &str) -> PathBuf {
    example_of("hover-flyby", name)
}

fn load_of(pair: &str, name: &str) -> AgentConfig {
    AgentConfig::load(&example_of(pair, name), &Overrides::default())
        .unwrap_or_else(|e| panic!("{pair}/{name}: {e}"))
}

fn load(name: &str) -> AgentConfig {
    load_of("hover-flyby", name)
}

fn uav(id: &str) -> UavId {
    UavId::new(id).unwrap_or_else(|e| panic!("{e}"))
}

/// A small valid file; tests break one line of it.
const VALID: &str = r#"uav = "b"

[route]
waypoints = [[-50, 5, 55], [50, 5, 55]]
speed_m_s = 1.0

[[device]]
id = "w1"
peer = "a"
offset = { forward = 0.3, left = 0.3, up = -0.1 }

[source.serial]
ports = [{ path = "/dev/ttyUSB0", device = "w1" }]
"#;

/// Parses `VALID` with `from` replaced by `to`, which must fail, and returns the error text.
#[track_caller]
fn broken(from: &str, to: &str) -> String {
    assert!(VALID.contains(from), "the template has no {from:?}");
    match AgentConfig::parse(&VALID.replace(from, to), "agent.toml", &Overrides::default()) {
        Ok(_) => panic!("accepted a configuration with {to:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_shipped_owner_and_visitor_examples_load() {
    for pair in PAIRS {
        let owner = load_of(pair, "owner.toml");
        assert_eq!(owner.uav, uav("a"));
        assert_eq!(owner.prefix, "swarm");
        assert_eq!(owner.spots.len(), 1);
        assert!(owner.master.is_some(), "{pair}: the owner carries the master");
        let visitor = load_of(pair, "visitor.toml");
        assert_eq!(visitor.devices.len(), 4);
        assert!(visitor.devices.iter().all(|d| d.peer == uav("a")));
        for config in [&owner, &visitor] {
            let SourceConfig::Sim(sim) = &config.source else { panic!("the examples run in simulation") };
            assert_eq!(sim.speed, 10.0);
            assert!(sim.scenario.is_file(), "scenario path not resolved: {}", sim.scenario.display());
            config.zenoh_config().unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn the_examples_describe_the_world_of_their_scenario() {
    for pair in PAIRS {
        let owner = load_of(pair, "owner.toml");
        let visitor = load_of(pair, "visitor.toml");
        let SourceConfig::Sim(sim) = &visitor.source else { panic!("the examples run in simulation") };
        let scenario = Scenario::load(&sim.scenario).unwrap_or_else(|e| panic!("{e}"));
        let start = scenario.timebase().time(0.0);
        // Every mount the agents publish is the one the simulator flies.
        let a = scenario.uav(&owner.uav).unwrap_or_else(|| panic!("{pair}: no UAV a"));
        let b = scenario.uav(&visitor.uav).unwrap_or_else(|| panic!("{pair}: no UAV b"));
        assert_eq!(owner.master, a.master, "{pair}: the owner's master");
        assert_eq!(visitor.receiver, b.receiver, "{pair}: the visitor's receiver");
        let mounts = |c: &AgentConfig| {
            c.devices.iter().map(|d| (d.id.clone(), d.peer.clone(), d.offset)).collect::<Vec<_>>()
        };
        let scenario_mounts =
            b.devices.iter().map(|d| (d.id.clone(), d.peer.clone(), d.offset)).collect::<Vec<_>>();
        assert_eq!(mounts(&visitor), scenario_mounts, "{pair}: the visitor's devices");
        // Both routes are the scenario's, on its clock.
        for (config, spec) in [(&owner, a), (&visitor, b)] {
            let route = Route::new(&config.route, start).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(
                route.start(),
                scenario.timebase().time(spec.route.start_s),
                "{pair}: {} starts",
                config.uav
            );
            let first = spec.route.waypoints[0];
            assert_eq!(
                route.state(start).position,
                Enu::new(first[0], first[1], first[2]),
                "{pair}: {}",
                config.uav
            );
        }
        // The spot sits where the scenario's beam does, relative to its owner.
        let spec = &scenario.spots[0];
        let body = Route::new(&owner.route, start).unwrap_or_else(|e| panic!("{e}")).state(start).position;
        let announced = owner.spots[0].announcement(&owner.uav, 1, start, start, &body);
        let centre = body.add(&spec.transmitter).add(&spec.centre);
        assert!(announced.centre.distance(&centre) < 1e-9, "{pair}: {:?} vs {centre:?}", announced.centre);
        assert_eq!(announced.transmitter_offset, Some(spec.transmitter), "{pair}: the spot is carried");
        assert_eq!(owner.spots[0].half_width_m, spec.half_width_m);
    }

    // The visitor's planned route meets the hovering owner's spot when the scenario says: B
    // leaves east = −50 m at scenario time 5 s, ramps to 1 m/s in 2 s over 1 m, then cruises,
    // so it is at east = −0.9 m after 2 + (49.1 − 1) / 1 = 50.1 s of flight, at 55.1 s.
    let (owner, visitor) = (load("owner.toml"), load("visitor.toml"));
    let SourceConfig::Sim(sim) = &visitor.source else { panic!("the examples run in simulation") };
    let scenario = Scenario::load(&sim.scenario).unwrap_or_else(|e| panic!("{e}"));
    let start = scenario.timebase().time(0.0);
    let route = Route::new(&visitor.route, start).unwrap_or_else(|e| panic!("{e}"));
    let body = Route::new(&owner.route, start).unwrap_or_else(|e| panic!("{e}")).state(start).position;
    let announcement = owner.spots[0].announcement(&owner.uav, 1, start, start, &body);
    let announcement = ultraspot_protocol::SpotAnnouncement {
        valid_until: scenario.timebase().time(1000.0),
        ..announcement
    };
    let pass = predict_pass(&route, &visitor.receiver, &announcement, None, 0.0, start)
        .unwrap_or_else(|| panic!("no pass"));
    let entry_s = scenario.timebase().seconds(pass.entry);
    let exit_s = scenario.timebase().seconds(pass.exit);
    assert!((entry_s - 55.1).abs() < 1e-6, "entry at {entry_s} s");
    assert!((exit_s - 56.9).abs() < 1e-6, "exit at {exit_s} s");
    let truth = ultraspot_sim::Simulation::new(&scenario, 1).truth()[0].clone();
    let truth_entry_s = scenario.timebase().seconds(truth.entry_time);
    assert!((truth_entry_s - entry_s).abs() < 0.5, "plan {entry_s} s vs true entry {truth_entry_s} s");
}

#[test]
fn a_bad_value_names_the_file_line_and_field() {
    // Line 5 of VALID is `speed_m_s = 1.0`.
    assert_eq!(
        broken("speed_m_s = 1.0", "speed_m_s = 0.0"),
        "agent.toml:5: route.speed_m_s: must be > 0 m/s"
    );
    assert_eq!(broken(r#"peer = "a""#, r#"peer = "b""#), "agent.toml:9: device[0].peer: is this UAV itself");
    assert_eq!(
        broken(r#"device = "w1""#, r#"device = "w9""#),
        "agent.toml:13: source.serial.ports[0].device: names no [[device]]"
    );
}

#[test]
fn a_malformed_value_names_its_line_and_field() {
    let typed = broken("speed_m_s = 1.0", r#"speed_m_s = "fast""#);
    assert!(typed.starts_with("agent.toml:5: route.speed_m_s: "), "{typed}");
    let id = broken(r#"uav = "b""#, r#"uav = "b/1""#);
    assert!(id.starts_with("agent.toml:1: uav: ") && id.contains("'/'"), "{id}");
    let unknown = broken("speed_m_s = 1.0", "speed = 1.0");
    assert!(unknown.starts_with("agent.toml:5: route.speed: unknown field `speed`"), "{unknown}");
    let source = broken("[source.serial]", "[source.radio]");
    assert!(source.starts_with("agent.toml:12: source: unknown variant `radio`"), "{source}");
}

#[test]
fn a_missing_required_table_is_named() {
    let text = VALID.split("[[device]]").next().unwrap_or_default();
    let error = AgentConfig::parse(text, "agent.toml", &Overrides::default()).map(|_| ());
    let message = error.map_err(|e| e.to_string());
    assert!(matches!(&message, Err(m) if m.contains("missing field `source`")), "{message:?}");
}

#[test]
fn command_line_overrides_win_over_the_file() {
    let overrides = Overrides {
        uav: Some(uav("c")),
        connect: vec!["tcp/10.0.0.1:7447".into()],
        listen: vec!["tcp/0.0.0.0:7448".into()],
        sim_start_unix_s: Some(1_767_225_600.0),
        sim_seed: Some(7),
    };
    let config = AgentConfig::load(&example("visitor.toml"), &overrides).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(config.uav, uav("c"));
    assert_eq!(config.zenoh.connect, ["tcp/10.0.0.1:7447"]);
    let SourceConfig::Sim(sim) = &config.source else { panic!("the example runs in simulation") };
    assert_eq!((sim.start_unix_s, sim.seed), (Some(1_767_225_600.0), 7));
    let zenoh = config.zenoh_config().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(zenoh.get_json("connect/endpoints").ok().as_deref(), Some(r#"["tcp/10.0.0.1:7447"]"#));
    assert_eq!(zenoh.get_json("listen/endpoints").ok().as_deref(), Some(r#"["tcp/0.0.0.0:7448"]"#));
    assert_eq!(zenoh.get_json("scouting/multicast/enabled").ok().as_deref(), Some("false"));

    // An override is checked like the file: a UAV id equal to a device's peer is refused.
    let clash = Overrides { uav: Some(uav("a")), ..Overrides::default() };
    let error = AgentConfig::load(&example("visitor.toml"), &clash).map(|_| ()).map_err(|e| e.to_string());
    assert!(matches!(&error, Err(m) if m.contains("device[0].peer: is this UAV itself")), "{error:?}");
}

#[test]
fn the_window_table_sets_k_the_guard_and_the_locks_and_a_faster_clock_stretches_the_times() {
    use ultraspot_agent::config::WindowConfig;
    use ultraspot_agent::coordinator::CoordinatorConfig;
    let text = format!(
        "{VALID}\n[window]\nsigmas = 2.0\nguard_ms = 5.0\ntrigger_tolerance_ms = 25.0\ncommit_lock_ms = 800.0\ncommit_lead_ms = 600.0\n"
    );
    let config =
        AgentConfig::parse(&text, "agent.toml", &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        config.window,
        WindowConfig {
            sigmas: 2.0,
            guard_ms: 5.0,
            trigger_tolerance_ms: 25.0,
            commit_lock_ms: 800.0,
            commit_lead_ms: 600.0
        }
    );
    let at_1x = config.window.apply(CoordinatorConfig::default(), 1.0);
    assert_eq!(
        (
            at_1x.visitor.window_sigmas,
            at_1x.visitor.guard_ns,
            at_1x.visitor.trigger_tolerance_ns,
            at_1x.revise_cutoff_ns,
            at_1x.visitor.commit_lead_ns
        ),
        (2.0, 5_000_000, 25_000_000, 800_000_000, 600_000_000)
    );
    // On a 10× simulated clock a round trip takes ten times as much common time.
    let at_10x = config.window.apply(CoordinatorConfig::default(), 10.0);
    assert_eq!(
        (at_10x.visitor.guard_ns, at_10x.visitor.trigger_tolerance_ns, at_10x.revise_cutoff_ns),
        (50_000_000, 250_000_000, 8_000_000_000)
    );
    assert_eq!(at_10x.visitor.retransmit_interval_ns, 10 * at_1x.visitor.retransmit_interval_ns);
    assert!(
        broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[window]\nsigmas = -1\n")
            .contains("window.sigmas: must be within 0…10")
    );
    assert!(
        broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[window]\ntrigger_tolerance_ms = -1\n")
            .contains("window.trigger_tolerance_ms: must be within 0…1000 ms")
    );
    let lock_before_lead = "speed_m_s = 1.0\n[window]\ncommit_lock_ms = 200.0\n";
    assert!(
        broken("speed_m_s = 1.0", lock_before_lead)
            .contains("window.commit_lock_ms: must be more than commit_lead_ms")
    );
}

#[test]
fn the_estimation_and_coordinator_tables_reach_the_node_and_bad_values_name_their_line() {
    let route = |c: &AgentConfig| Route::new(&c.route, CommonTime::from_secs_f64(1_735_689_600.0)).unwrap();
    let defaults = AgentConfig::parse(VALID, "agent.toml", &Overrides::default()).expect("valid");
    let node = defaults.node_config(route(&defaults), 1.0).coordinator;
    let built_in = ultraspot_agent::coordinator::CoordinatorConfig::default();
    assert_eq!(
        (node.method, node.lock, node.negotiation_horizon_ns, node.route_sigma_ns, node.area_margin_m),
        (
            built_in.method,
            built_in.lock,
            built_in.negotiation_horizon_ns,
            built_in.route_sigma_ns,
            built_in.area_margin_m
        ),
        "absent tables keep the built-in defaults"
    );
    let text = format!(
        "{VALID}\n[estimation]\nmethod = \"paper\"\nlock_range_m = 40.0\nlock_min_speed_m_s = 0.3\n\
         [coordinator]\nnegotiation_horizon_s = 30.0\nroute_sigma_ms = 150.0\nroute_gate_sigmas = 4.0\n\
         area_margin_m = 35.0\n"
    );
    let config = AgentConfig::parse(&text, "agent.toml", &Overrides::default()).expect("valid");
    let node = config.node_config(route(&config), 1.0).coordinator;
    assert_eq!(node.method, EstimateMethod::PaperHovering);
    assert_eq!((node.lock.range_m, node.lock.min_speed_mps), (40.0, 0.3));
    assert_eq!((node.negotiation_horizon_ns, node.route_sigma_ns), (30_000_000_000, 150_000_000));
    assert_eq!((node.route_gate_sigmas, node.area_margin_m), (4.0, 35.0));
    let unknown = broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[estimation]\nmethod = \"kalman\"\n");
    assert!(unknown.contains("estimation.method") && unknown.contains("unknown variant"), "{unknown}");
    let far = broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[coordinator]\nnegotiation_horizon_s = 90.0\n");
    assert!(far.contains("coordinator.negotiation_horizon_s: must be > 0 and < 60 s"), "{far}");
    let slow = broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[estimation]\nlock_range_m = 0.0\n");
    assert!(slow.contains(":") && slow.contains("estimation.lock_range_m: must be > 0"), "{slow}");
}

#[test]
fn the_estimators_parameters_reach_the_node_and_the_rest_keep_their_defaults() {
    let route = |c: &AgentConfig| Route::new(&c.route, CommonTime::from_secs_f64(1_735_689_600.0)).unwrap();
    let defaults = AgentConfig::parse(VALID, "agent.toml", &Overrides::default()).expect("valid");
    let built_in = defaults.node_config(route(&defaults), 1.0).coordinator.estimators;
    assert_eq!(built_in, ultraspot_agent::estimation::EstimatorParams::default(), "absent tables: defaults");
    let text = format!(
        "{VALID}\n[estimation.fusion]\nrange_sigma_m = 0.02\naccel_noise = 0.2\nlock_sigma_m = 0.05\n\
         gate_sigmas = 4.0\n[estimation.paper]\nrange_noise_m = 0.006\n[estimation.position]\n\
         window_ms = 3000.0\nrtk_sigma_m = 0.05\ngnss_sigma_m = 3.0\n"
    );
    let config = AgentConfig::parse(&text, "agent.toml", &Overrides::default()).expect("valid");
    let params = config.node_config(route(&config), 1.0).coordinator.estimators;
    let f = params.fusion;
    assert_eq!((f.range_sigma_m, f.accel_noise, f.lock_sigma_m, f.gate_sigmas), (0.02, 0.2, 0.05, 4.0));
    assert_eq!(
        (f.rtk_speed_sigma_mps, f.cross_track_walk),
        (built_in.fusion.rtk_speed_sigma_mps, built_in.fusion.cross_track_walk),
        "what the table leaves out keeps its default"
    );
    assert_eq!(params.paper.range_noise_m, 0.006);
    let p = params.position;
    assert_eq!((p.window_ns, p.rtk_sigma_m, p.gnss_sigma_m), (3_000_000_000, 0.05, 3.0));
    let zero = broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[estimation.fusion]\nrange_sigma_m = 0.0\n");
    assert!(zero.contains("estimation.fusion.range_sigma_m: must be > 0 and ≤ 10 m"), "{zero}");
    let typo = broken("speed_m_s = 1.0", "speed_m_s = 1.0\n[estimation.fusion]\nrange_sigma = 0.01\n");
    assert!(typo.contains("estimation.fusion") && typo.contains("unknown field"), "{typo}");
}

#[test]
fn a_carried_spot_is_announced_where_its_uav_is_and_a_spot_needs_one_kind_of_origin() {
    let carried = format!(
        "{VALID}\n[[spot]]\nid = \"s1\"\ntransmitter = {{ east = 0, north = 0, up = -0.5 }}\n\
         axis = {{ east = 0, north = 1, up = 1 }}\nrange_m = 7.0710678118654755\n"
    );
    let config =
        AgentConfig::parse(&carried, "agent.toml", &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let now = CommonTime::from_secs_f64(1_000.0);
    let at = config.spots[0].announcement(&config.uav, 1, now, now, &Enu::new(10.0, 0.0, 50.0));
    assert!(at.beam_origin.distance(&Enu::new(10.0, 0.0, 49.5)) < 1e-9, "{:?}", at.beam_origin);
    assert!(at.centre.distance(&Enu::new(10.0, 5.0, 54.5)) < 1e-9, "{:?}", at.centre);
    assert_eq!(at.transmitter_offset, Some(Enu::new(0.0, 0.0, -0.5)));
    let both =
        carried.replace("transmitter = {", "beam_origin = { east = 0, north = 0, up = 0 }\ntransmitter = {");
    let error =
        AgentConfig::parse(&both, "agent.toml", &Overrides::default()).map(|_| ()).map_err(|e| e.to_string());
    assert!(matches!(&error, Err(m) if m.contains("not both")), "{error:?}");
}

#[test]
fn a_zenoh_config_file_is_the_base_and_the_table_goes_on_top() {
    let dir = std::env::temp_dir().join(format!("ultraspot-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(
        dir.join("zenoh.json5"),
        "{ mode: 'client', connect: { endpoints: ['tcp/10.9.9.9:7447'] } }",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.join("bad.json5"), "{ mode: ").unwrap_or_else(|e| panic!("{e}"));
    let with = |zenoh: &str| {
        let text = format!("{VALID}\n[zenoh]\n{zenoh}\n");
        let path = dir.join("agent.toml");
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        AgentConfig::load(&path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}")).zenoh_config()
    };

    let file_only = with(r#"config_file = "zenoh.json5""#).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(file_only.get_json("mode").ok().as_deref(), Some(r#""client""#));
    assert_eq!(file_only.get_json("connect/endpoints").ok().as_deref(), Some(r#"["tcp/10.9.9.9:7447"]"#));

    let on_top = with("config_file = \"zenoh.json5\"\nmode = \"peer\"").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(on_top.get_json("mode").ok().as_deref(), Some(r#""peer""#));
    assert_eq!(on_top.get_json("connect/endpoints").ok().as_deref(), Some(r#"["tcp/10.9.9.9:7447"]"#));

    let bad = with(r#"config_file = "bad.json5""#);
    assert!(
        matches!(&bad, Err(ConfigError::Zenoh { key, .. }) if key == "config_file"),
        "{:?}",
        bad.map(|_| ())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_spot_given_by_axis_and_range_has_its_centre_on_the_axis() {
    let text = format!(
        "{VALID}\n[[spot]]\nid = \"s1\"\nbeam_origin = {{ east = 0, north = 0, up = 50 }}\n\
         axis = {{ east = 0, north = 2, up = 2 }}\nrange_m = 7.0710678118654755\n"
    );
    let config =
        AgentConfig::parse(&text, "agent.toml", &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let now = CommonTime::from_secs_f64(1_000.0);
    // A fixed spot stays put wherever its UAV is.
    let announcement = config.spots[0].announcement(&config.uav, 3, now, now, &Enu::new(9.0, 9.0, 9.0));
    let centre = announcement.centre;
    assert!(centre.distance(&Enu::new(0.0, 5.0, 55.0)) < 1e-9, "{centre:?}");
    assert_eq!(announcement.transmitter_offset, None);
    assert_eq!(config.zenoh.mode, None::<ZenohMode>);

    // Without `valid_until_unix_s` an announcement is valid for a rolling 60 s from now.
    assert_eq!(announcement.valid_until.nanos_since(now), 60_000_000_000);
    // Announced again 10 s later: the start stays, the end rolls on.
    let again = config.spots[0].announcement(&config.uav, 3, now, now + 10_000_000_000, &Enu::ZERO);
    assert_eq!((again.valid_from, again.valid_until.nanos_since(now)), (now, 70_000_000_000));
    assert_eq!(ultraspot_protocol::Message::validate(&announcement), Ok(()));

    let neither = text.replace("axis = { east = 0, north = 2, up = 2 }\n", "");
    let error = AgentConfig::parse(&neither, "agent.toml", &Overrides::default()).map(|_| ());
    let message = error.map_err(|e| e.to_string());
    assert!(
        matches!(&message, Err(m) if m.contains("spot[0].centre: give `centre`, or `axis` and `range_m`")),
        "{message:?}"
    );
}

/// `VALID` plus `extra` tables, parsed.
fn with(extra: &str) -> Result<AgentConfig, String> {
    AgentConfig::parse(&format!("{VALID}\n{extra}"), "agent.toml", &Overrides::default())
        .map_err(|e| e.to_string())
}

#[test]
fn an_autopilot_link_takes_mavproxy_endpoints_and_sensible_defaults() {
    let config = with("[mavlink]\nendpoint = \"udpin:0.0.0.0:14540\"\n").unwrap_or_else(|e| panic!("{e}"));
    let mavlink = config.mavlink.unwrap_or_else(|| panic!("a [mavlink] table"));
    assert_eq!((mavlink.system_id, mavlink.autopilot_component, mavlink.component_id), (1, 1, 191));
    assert_eq!((mavlink.origin, mavlink.timesync_interval_ms), (None, 1_000));
    assert!(!config.guidance.send_to_autopilot, "guidance is never sent unless asked for");
    // Line 16 is the endpoint of the appended table.
    let bad = with("[mavlink]\nendpoint = \"tcp:127.0.0.1:5760\"\n").map(|_| ());
    assert!(
        matches!(&bad, Err(m) if m.starts_with("agent.toml:16: mavlink.endpoint: unknown link kind")),
        "{bad:?}"
    );
}

#[test]
fn guidance_limits_are_checked_and_sending_needs_an_autopilot() {
    let orphan = with("[guidance]\nsend_to_autopilot = true\n").map(|_| ());
    assert_eq!(
        orphan,
        Err("agent.toml:16: guidance.send_to_autopilot: needs a [mavlink] autopilot link".into())
    );
    let fast = with("[guidance]\nrate_hz = 100.0\n").map(|_| ());
    assert_eq!(fast, Err("agent.toml:16: guidance.rate_hz: must be > 0 and ≤ 50 Hz".into()));
    let stranger = with("[guidance]\nfootprint = [{ device = \"w9\", rssi_dbm = -50.0 }]\n").map(|_| ());
    assert!(
        matches!(&stranger, Err(m) if m.contains("guidance.footprint[0].device: names no [[device]]")),
        "{stranger:?}"
    );
}

#[test]
fn an_autopilot_needs_real_wiwi_devices_not_a_simulated_world() {
    let text = VALID.replace(
        "[source.serial]\nports = [{ path = \"/dev/ttyUSB0\", device = \"w1\" }]",
        "[source.replay]\nlog = \"flight.jsonl\"",
    );
    let error = AgentConfig::parse(
        &format!("{text}\n[mavlink]\nendpoint = \"udpin:127.0.0.1:14540\"\n"),
        "agent.toml",
        &Overrides::default(),
    )
    .map(|_| ())
    .map_err(|e| e.to_string());
    assert!(matches!(&error, Err(m) if m.contains("mavlink.endpoint: needs [source.serial]")), "{error:?}");
    // With an autopilot, a serial source may have no Wi-Wi port at all.
    let bare = VALID.replace("ports = [{ path = \"/dev/ttyUSB0\", device = \"w1\" }]", "ports = []");
    let config = AgentConfig::parse(
        &format!("{bare}\n[mavlink]\nendpoint = \"udpin:127.0.0.1:14540\"\n"),
        "agent.toml",
        &Overrides::default(),
    );
    assert!(config.is_ok(), "{:?}", config.err().map(|e| e.to_string()));
}

const TLS_AND_SIGNING: &str = "\n[tls]\nca = \"ca.pem\"\ncertificate = \"b/cert.pem\"\nprivate_key = \"b/key.pem\"\n\
     [signing]\nkey = \"b/signing.pem\"\nroster = \"roster.toml\"\n";

#[test]
fn with_tls_every_endpoint_must_be_encrypted() {
    let tls = TLS_AND_SIGNING;
    let with = |zenoh: &str| format!("{VALID}\n[zenoh]\n{zenoh}\n{tls}");
    let plain =
        AgentConfig::parse(&with("listen = [\"tcp/127.0.0.1:7447\"]"), "agent.toml", &Overrides::default());
    let message = plain.err().map(|e| e.to_string()).unwrap_or_default();
    assert_eq!(
        message,
        "agent.toml:16: zenoh.listen[0]: tcp/127.0.0.1:7447 is not encrypted: with [tls] every endpoint is tls/HOST:PORT"
    );
    // Listening needs a certificate that serves the address (`ultraspot keys --listen-host`).
    let dir = std::env::temp_dir().join(format!("ultraspot-config-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let uav = |id: &str| id.parse::<UavId>().unwrap();
    keys::generate(&KeySet {
        out: dir.clone(),
        uavs: vec![uav("a"), uav("b")],
        operators: vec![],
        router_hosts: vec![],
        listen_hosts: [(uav("b"), vec!["127.0.0.2".to_owned()])].into(),
        valid_days: 1,
        keys: Keys::default(),
        router_listen: vec![],
    })
    .unwrap();
    let member = |id: &str, listen: &str| {
        let tls = TLS_AND_SIGNING
            .replace("\"ca.pem", &format!("\"{}/ca.pem", dir.display()))
            .replace("\"b/", &format!("\"{}/{id}/", dir.display()));
        let text = format!("{VALID}\n[zenoh]\nlisten = [\"{listen}\"]\n{tls}");
        let config =
            AgentConfig::parse(&text, "agent.toml", &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
        config.zenoh_config().map(|zenoh| format!("{zenoh}")).map_err(|e| e.to_string())
    };
    let json = member("b", "tls/127.0.0.2:7447").unwrap_or_else(|e| panic!("{e}"));
    assert!(json.contains("b/cert.pem") && json.contains("\"enable_mtls\":true"), "{json}");
    let at_the_routers = member("b", "tls/127.0.0.1:7447").err().unwrap_or_default();
    assert!(
        at_the_routers.contains("zenoh listen/endpoints: tls/127.0.0.1:7447:")
            && at_the_routers.contains("b/cert.pem serves 127.0.0.2, not 127.0.0.1"),
        "{at_the_routers}"
    );
    let client = member("a", "tls/127.0.0.2:7447").err().unwrap_or_default();
    assert!(
        client.contains("a/cert.pem is a client's certificate") && client.contains("--reissue"),
        "{client}"
    );
    // Listening everywhere, a serving certificate is all that can be checked.
    assert!(member("b", "tls/0.0.0.0:7447").is_ok());
    assert!(member("b", "tls/[::]:7447").is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tls_fails_closed_without_signing_or_mtls() {
    let tls = "\n[tls]\nca = \"ca.pem\"\ncertificate = \"b/cert.pem\"\nprivate_key = \"b/key.pem\"\n";
    let error = |text: &str| {
        AgentConfig::parse(text, "agent.toml", &Overrides::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let message = error(&format!("{VALID}\n{tls}"));
    assert!(message.contains("signing: [tls] needs [signing] too"), "{message}");
    let message =
        error(&format!("{VALID}\n{TLS_AND_SIGNING}").replace("[signing]", "mtls = false\n[signing]"));
    assert!(message.contains("tls.mtls: must be true for an agent"), "{message}");
}

#[test]
fn with_tls_the_merged_zenoh_configuration_holds_no_plain_endpoint_and_no_default_scouting() {
    // Nothing in [zenoh]: Zenoh's defaults (a plain tcp/[::]:0 listener for a peer, multicast
    // scouting on) must not survive.
    let config =
        AgentConfig::parse(&format!("{VALID}\n{TLS_AND_SIGNING}"), "agent.toml", &Overrides::default())
            .unwrap_or_else(|e| panic!("{e}"));
    let zenoh = config.zenoh_config().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(zenoh.get_json("listen/endpoints").unwrap(), "[]");
    assert_eq!(zenoh.get_json("scouting/multicast/enabled").unwrap(), "false");

    // A zenoh config file that adds a plain endpoint is refused, naming the file and the key.
    let dir = std::env::temp_dir().join(format!("ultraspot-config-merged-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("zenoh.json5");
    std::fs::write(&file, r#"{ connect: { endpoints: ["tcp/127.0.0.1:7447"] } }"#).unwrap();
    let text = format!("{VALID}\n[zenoh]\nconfig_file = {:?}\n{TLS_AND_SIGNING}", file.display().to_string());
    let config =
        AgentConfig::parse(&text, "agent.toml", &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let message = config.zenoh_config().err().map(|e| e.to_string()).unwrap_or_default();
    assert_eq!(
        message,
        format!(
            "{}: zenoh connect/endpoints: tcp/127.0.0.1:7447 is not encrypted: with [tls] every endpoint is \
             tls/HOST:PORT",
            file.display()
        )
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_missing_key_file_names_its_setting_and_path() {
    let dir = std::env::temp_dir().join(format!("ultraspot-config-keys-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("signing.pem"), "").unwrap();
    let text = format!("{VALID}\n[signing]\nkey = \"signing.pem\"\nroster = \"roster.toml\"\n");
    std::fs::write(dir.join("agent.toml"), text).unwrap();
    let error = AgentConfig::load(&dir.join("agent.toml"), &Overrides::default()).map(|_| ()).unwrap_err();
    let message = error.to_string();
    assert!(message.starts_with(&format!("{}:", dir.join("agent.toml").display())), "{message}");
    let expected = format!("signing.roster: {} is not a file", dir.join("roster.toml").display());
    assert!(message.ends_with(&expected), "{message}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_signing_skew_beyond_a_minute_or_of_zero_is_refused() {
    for skew in [0, 600_000] {
        let text = format!(
            "{VALID}\n[signing]\nkey = \"b/signing.pem\"\nroster = \"roster.toml\"\nmax_skew_ms = {skew}\n"
        );
        let message = AgentConfig::parse(&text, "agent.toml", &Overrides::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.contains("signing.max_skew_ms: must be 1–60000 ms"), "{skew}: {message}");
    }
}
