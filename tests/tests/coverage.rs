//! The windows the agents fire cover the passes they fly.
//!
//! Two `ultraspot agent` processes per seed, from the shipped configurations a user starts
//! (`configs/hover-flyby/` and `configs/counter-flyby/`), on loopback, on the simulation's 10×
//! clock: for five seeds of each, the visitor's fired window (the instants its trigger was
//! fired for) must contain the true stay of that seed's visitor in the owner's spot, as the
//! simulator computes it from the very world the agents play, and the owner must have fired
//! the same window. A window that fires on time but misses the pass fails here.
//!
//! The window is judged at its planned instants: on the 10× clock a host that wakes 5 ms late
//! (a loaded two-core machine does) fires 50 ms of scenario time late, which says nothing
//! about the estimate; how late the trigger itself fires is bounded in host time here and
//! measured by the trigger benchmark.

use std::path::Path;
use std::time::Duration;

use ultraspot_protocol::{TriggerEdge, TriggerEvent};
use ultraspot_sim::{Scenario, Simulation};
use ultraspot_tests::*;

/// Seeds flown per pair.
const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
/// Playback speed of the shipped configurations.
const SPEED: f64 = 10.0;
/// Latest a trigger may fire after its instant, host ms: far beyond a healthy wake-up (well
/// under 1 ms), well inside the shortest window.
const MAX_HOST_LATENESS_MS: f64 = 30.0;

/// The visitor's and the owner's window for the pass, from their trigger events.
fn window(events: &[TriggerEvent], uav: &str) -> Option<(TriggerEvent, TriggerEvent)> {
    let on = events.iter().find(|e| e.uav.as_str() == uav && e.edge == TriggerEdge::On)?;
    let off = events.iter().find(|e| {
        e.uav.as_str() == uav
            && e.edge == TriggerEdge::Off
            && e.schedule == on.schedule
            && e.epoch >= on.epoch
    })?;
    Some((on.clone(), off.clone()))
}

/// Flies one seed of `pair` and checks the visitor's fired window against the true pass.
async fn fly_seed(pair: &str, seed: u64) -> String {
    let configs = workspace().join("configs").join(pair);
    let logs = std::env::temp_dir().join(format!("ultraspot-coverage-{}-{pair}-{seed}", std::process::id()));
    let owner_config = configs.join("owner.toml");
    let scenario_file = ultraspot_agent::config::AgentConfig::load(&owner_config, &Default::default())
        .ok()
        .and_then(|c| match c.source {
            ultraspot_agent::config::SourceConfig::Sim(sim) => Some(sim.scenario),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{pair}: the owner's configuration runs a simulation"));
    let scenario = Scenario::load(Path::new(&scenario_file)).unwrap_or_else(|e| panic!("{e}"));
    let truth = Simulation::new(&scenario, seed).truth().to_vec();
    assert_eq!(truth.len(), 1, "{pair} seed {seed}: one pass of b through a's spot: {truth:?}");
    let pass = &truth[0];
    let (owner_port, visitor_port) = (free_port(), free_port());
    let _ = ultraspot_binary();
    let start = sim_start_in(Duration::from_secs(3));
    let common = |extra: Vec<String>| {
        let mut args =
            vec!["--sim-start".to_owned(), format!("{start}"), "--sim-seed".into(), seed.to_string()];
        args.extend(extra);
        args
    };
    let owner = AgentProcess::start(
        "owner",
        &owner_config,
        &common(vec!["--listen".into(), endpoint(owner_port)]),
        &logs,
    );
    let visitor = AgentProcess::start(
        "visitor",
        &configs.join("visitor.toml"),
        &common(vec!["--listen".into(), endpoint(visitor_port), "--connect".into(), endpoint(owner_port)]),
        &logs,
    );
    let observer = Observer::connect(&[owner_port, visitor_port]).await;
    let mut triggers = observer.watch::<TriggerEvent>("swarm/*/trigger").await;
    // The pass ends `exit` s into the scenario: on the 10× clock that long / 10 after the start.
    let exit_s = scenario.timebase().seconds(pass.exit_time);
    let until = Duration::from_secs_f64(3.0 + exit_s / SPEED + 3.0);
    let fired: Vec<TriggerEvent> =
        collect(&mut triggers, 4, until).await.into_iter().map(|(_, e)| e).collect();
    let context = format!("owner log:\n{}\nvisitor log:\n{}", owner.output(), visitor.output());
    let (owner_exit, visitor_exit) =
        (owner.stop(Duration::from_secs(5)), visitor.stop(Duration::from_secs(5)));
    observer.close().await;

    let (on, off) = window(&fired, "b")
        .unwrap_or_else(|| panic!("{pair} seed {seed}: b fired no window: {fired:#?}\n{context}"));
    let (owner_on, owner_off) = window(&fired, "a")
        .unwrap_or_else(|| panic!("{pair} seed {seed}: a fired no window: {fired:#?}\n{context}"));
    let ms = |ns: i64| ns as f64 / 1e6;
    let report = format!(
        "{pair} seed {seed}: on {:+.0} ms before the true entry, off {:+.0} ms after the true exit (fired late by on {:.1} / off {:.1} ms of scenario time)",
        ms(pass.entry_time.nanos_since(on.planned_time)),
        ms(off.planned_time.nanos_since(pass.exit_time)),
        ms(on.lateness_ns()),
        ms(off.lateness_ns()),
    );
    assert!(
        on.planned_time <= pass.entry_time && off.planned_time >= pass.exit_time,
        "{report}: the fired window [{}, {}] does not cover the true pass [{}, {}]\n{context}",
        on.planned_time,
        off.planned_time,
        pass.entry_time,
        pass.exit_time
    );
    for edge in [&on, &off, &owner_on, &owner_off] {
        let host_ms = ms(edge.lateness_ns()) / SPEED;
        assert!(
            (0.0..=MAX_HOST_LATENESS_MS).contains(&host_ms),
            "{report}: {} fired {:?} {host_ms:.1} host ms after its instant\n{context}",
            edge.uav,
            edge.edge
        );
    }
    assert_eq!(
        (owner_on.planned_time, owner_off.planned_time, &owner_on.schedule),
        (on.planned_time, off.planned_time, &on.schedule),
        "{pair} seed {seed}: the owner fired another window\n{context}"
    );
    assert!(owner_exit.success() && visitor_exit.success(), "{pair} seed {seed}: clean exits\n{context}");
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fired_window_covers_the_true_pass_in_five_seeds_of_both_fly_bys() {
    let mut reports = Vec::new();
    for pair in ["hover-flyby", "counter-flyby"] {
        for seed in SEEDS {
            reports.push(fly_seed(pair, seed).await);
        }
    }
    for report in &reports {
        println!("{report}");
    }
    assert_eq!(reports.len(), 2 * SEEDS.len());
}
