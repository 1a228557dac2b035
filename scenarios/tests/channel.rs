//! The Wi-Wi channel model: its statistics are the ones configured.

mod common;

use std::f64::consts::PI;

use common::{device, two_uavs};
use ultraspot_protocol::log::LogRecord;
use ultraspot_protocol::{CommonTime, WIWI_WAVELENGTH_M, WiWiSample};
use ultraspot_scenarios::channel::{WiWiDevice, wrap_phase};
use ultraspot_scenarios::simulation::Source;
use ultraspot_scenarios::{Scenario, Summary, World};

/// Every report the single device of `scenario` delivers in `duration_s` s.
fn reports(scenario: &Scenario, seed: u64, duration_s: f64) -> (World, Vec<WiWiSample>) {
    let world = World::new(scenario, seed);
    let mut devices = WiWiDevice::all(scenario, &world, seed, duration_s);
    assert_eq!(devices.len(), 1);
    let mut samples = Vec::new();
    while let Some((_, record)) = devices[0].next_record(&world) {
        if let LogRecord::Wiwi(s) = record {
            samples.push(s);
        }
    }
    (world, samples)
}

/// B hovers 10 m west of A facing it, with one device at `forward` m on its body axis: in
/// front of the body (+0.3) it sees A clear, behind it (−0.3) the body blocks the line.
fn static_link(forward: f64) -> Scenario {
    two_uavs("{ waypoints = [[10, 0, 0]] }", "{ waypoints = [[0, 0, 0]] }", &device(forward, 0.0, 0.0), "")
}

fn loss_rate(samples: &[WiWiSample]) -> f64 {
    let mut summary = Summary::new(CommonTime::EPOCH);
    samples.iter().for_each(|s| summary.observe(&LogRecord::Wiwi(s.clone())));
    summary.devices.values().next().map_or(1.0, |c| c.loss_rate())
}

#[test]
fn loss_rate_of_a_clear_link_is_the_configured_one() {
    // 100 000 reports; losses come in bursts of ~10 reports, so the rate is known to about
    // ±0.005 (1σ): 0.02 is four sigma.
    let scenario = static_link(0.3);
    let (_, samples) = reports(&scenario, 11, 5000.0);
    let expected = scenario.channel.expected_loss_rate(0.0);
    let measured = loss_rate(&samples);
    assert!((measured - expected).abs() < 0.02, "measured {measured}, configured {expected}");
}

#[test]
fn loss_rate_of_a_shadowed_link_is_the_configured_one() {
    let scenario = static_link(-0.3);
    let (_, samples) = reports(&scenario, 12, 5000.0);
    let expected = scenario.channel.expected_loss_rate(1.0);
    let measured = loss_rate(&samples);
    assert!(expected > 0.75, "the defaults shadow to the paper's ~80 % loss, not {expected}");
    assert!((measured - expected).abs() < 0.02, "measured {measured}, configured {expected}");
}

#[test]
fn rssi_follows_path_loss_minus_shadowing_with_the_configured_noise() {
    // 20 000 reports of σ = 1.5 dB: the mean is known to 0.011 dB, the σ to 0.7 %.
    for (forward, shadow_db) in [(0.3, 0.0), (-0.3, 20.0)] {
        let scenario = static_link(forward);
        let (_, samples) = reports(&scenario, 13, 5000.0);
        let c = &scenario.channel;
        let expected = c.path_rssi_dbm(10.0 - forward) - shadow_db;
        let n = samples.len() as f64;
        let mean = samples.iter().map(|s| s.rssi_dbm).sum::<f64>() / n;
        let sigma = (samples.iter().map(|s| (s.rssi_dbm - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(n > 15_000.0, "{n}");
        assert!((mean - expected).abs() < 0.06, "mean {mean} dBm, expected {expected} dBm");
        assert!((sigma / c.rssi_noise_db - 1.0).abs() < 0.04, "σ {sigma} dB");
    }
}

#[test]
fn phase_stays_in_the_half_open_interval() {
    assert_eq!(wrap_phase(PI), PI);
    assert_eq!(wrap_phase(-PI), PI);
    assert!((wrap_phase(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    let scenario = two_uavs(
        "{ waypoints = [[0, 0, 50]] }",
        "{ waypoints = [[-50, 5, 55], [50, 5, 55]] }",
        &device(0.3, 0.3, -0.1),
        "",
    );
    let (_, samples) = reports(&scenario, 14, 100.0);
    assert!(samples.len() > 1000);
    assert!(samples.iter().all(|s| s.phase_rad > -PI && s.phase_rad <= PI));
}

/// The worst range error of phase unwrapped by continuity against the geometry's distance,
/// m, over a noiseless, lossless fly-by past a master 50 m up, with `channel` lines added.
fn worst_unwrapped_range_error(channel: &str) -> f64 {
    let quiet = format!(
        "[channel]\nphase_noise_rad = 0.0\nshadow_phase_noise_rad = 0.0\nloss_good = 0.0\nloss_bad = 0.0\n\
         timestamp_jitter_ns = 0.0\nclock_offset_ns = 0.0\nsensitivity_dbm = -130.0\n{channel}"
    );
    let scenario = two_uavs(
        "{ waypoints = [[0, 0, 50]] }",
        "{ waypoints = [[-50, 5, 55], [50, 5, 55]] }",
        &device(0.3, 0.3, -0.1),
        &quiet,
    );
    let (world, samples) = reports(&scenario, 15, 110.0);
    assert_eq!(samples.len(), 110 * 20, "a lossless link delivers every report");
    assert!(samples.windows(2).all(|p| p[1].seq == p[0].seq + 1));
    let timebase = scenario.timebase();
    let devices = WiWiDevice::all(&scenario, &world, 15, 110.0);
    let true_distance = |s: &WiWiSample| {
        let t = timebase.seconds(s.time);
        devices[0].geometry(&world.state(1, t), &world.state(0, t)).distance_m
    };
    let d0 = true_distance(&samples[0]);
    let mut unwrapped = samples[0].phase_rad;
    let mut worst: f64 = 0.0;
    for pair in samples.windows(2) {
        unwrapped += wrap_phase(pair[1].phase_rad - pair[0].phase_rad);
        let d = d0 - WIWI_WAVELENGTH_M / (2.0 * PI) * (unwrapped - samples[0].phase_rad);
        worst = worst.max((d - true_distance(&pair[1])).abs());
    }
    worst
}

#[test]
fn noiseless_phase_unwraps_back_to_the_true_distance() {
    // No noise, no loss (not even below sensitivity), no clock error, no ground reflection:
    // unwrapping by continuity (the radial speed, ≤ 1 m/s, is far below λ/2 · 20 Hz) and
    // d = d0 − (λ/2π)(φ − φ0) (SPEC §3) must give the exact antenna-to-antenna distance of
    // the geometry, tilt and body offsets included.
    let worst = worst_unwrapped_range_error("ground_reflection = false\n");
    assert!(worst < 1e-6, "worst range error {worst} m");
}

#[test]
fn fifty_metres_up_the_grounds_reflection_ripples_the_range_by_millimetres() {
    // The same fly-by with the ground's reflection on (the default): the ripple is all the
    // error, about 2 mm at these heights (ρ below 0.05, `multipath`'s own test).
    let worst = worst_unwrapped_range_error("");
    assert!((0.0015..0.003).contains(&worst), "worst range error {worst} m");
}
