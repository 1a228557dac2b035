//! Throughput of the estimation core: samples per second of the fusion pipeline on four
//! devices, of the paper baseline, and of the robust unwrapper alone.
//!
//! `cargo bench -p ultraspot-agent --bench estimation`

use std::f64::consts::{PI, TAU};
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ultraspot_estimation::phase::{RobustUnwrapper, UnwrapConfig};
use ultraspot_estimation::{PassSetup, RangeLock, Scenario};
use ultraspot_protocol::{CommonTime, EstimateMethod, UavId, WIWI_WAVELENGTH_M, WiWiSample};

/// 20 s of a 1 m/s fly-by at 20 Hz on every device, as the estimators receive it.
const TICKS: usize = 400;

fn wrap(phase: f64) -> f64 {
    let p = phase.rem_euclid(TAU);
    if p > PI { p - TAU } else { p }
}

fn samples(setup: &PassSetup) -> Vec<WiWiSample> {
    (0..TICKS)
        .flat_map(|tick| {
            let secs = tick as f64 * 0.05;
            setup.devices.iter().map(move |mount| {
                let along = -50.0 + secs + mount.offset.forward;
                let range = (along * along + 50.0).sqrt();
                WiWiSample {
                    uav: setup.visitor.clone(),
                    device: mount.device.clone(),
                    peer: setup.owner.clone(),
                    seq: tick as u32,
                    time: setup.lock.time + (secs * 1e9) as i64,
                    phase_rad: wrap(-TAU * range / WIWI_WAVELENGTH_M),
                    rssi_dbm: -60.0,
                }
            })
        })
        .collect()
}

fn pipelines(c: &mut Criterion) {
    let (owner, visitor) = (UavId::new("uav-a").unwrap(), UavId::new("uav-b").unwrap());
    let lock = RangeLock {
        time: CommonTime::from_nanos(1_000_000_000),
        distance_m: 50.5,
        rate_mps: 0.0,
        fix: ultraspot_protocol::FixKind::Rtk,
    };
    let setup = PassSetup::paper(owner, visitor, Scenario::OwnerHovering, lock).unwrap();
    let input = samples(&setup);
    let mut group = c.benchmark_group("estimation");
    group.throughput(Throughput::Elements(input.len() as u64));
    for method in [EstimateMethod::Fusion, EstimateMethod::PaperHovering] {
        // One prediction per tick (every fourth sample), as the agent publishes them.
        group.bench_function(format!("{method:?} pipeline, 4 devices, predict each tick"), |b| {
            b.iter(|| {
                let mut estimator = setup.build(method, &Default::default()).unwrap();
                for (i, sample) in input.iter().enumerate() {
                    estimator.on_wiwi(sample).unwrap();
                    if i % 4 == 3 {
                        black_box(estimator.predict(sample.time));
                    }
                }
            })
        });
    }
    let device0: Vec<&WiWiSample> = input.iter().step_by(4).collect();
    group.throughput(Throughput::Elements(device0.len() as u64));
    group.bench_function("robust unwrapper alone", |b| {
        b.iter(|| {
            let first = device0[0];
            let mut unwrapper = RobustUnwrapper::new(
                UnwrapConfig::default(),
                WIWI_WAVELENGTH_M,
                first.time,
                50.5,
                first.phase_rad,
            );
            for sample in &device0[1..] {
                black_box(unwrapper.push(sample.time, sample.phase_rad, None));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, pipelines);
criterion_main!(benches);
