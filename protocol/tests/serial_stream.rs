//! The serial framer recovers every good line from a stream of noise, whatever the chunking.

use std::f64::consts::PI;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use ultraspot_protocol::serial::{Framer, SerialReport, parse_line};
use ultraspot_protocol::{CommonTime, DeviceId};

fn report() -> impl Strategy<Value = SerialReport> {
    ("[a-z0-9]{1,8}", any::<u32>(), 0..i64::MAX, -PI + 1e-9..=PI, -130.0f64..0.0).prop_map(
        |(device, seq, t, phase_rad, rssi_dbm)| SerialReport {
            device: DeviceId::new(device).unwrap(),
            seq,
            time: CommonTime(t),
            phase_rad,
            rssi_dbm,
        },
    )
}

/// Noise that cannot forge a line: no `$`, so every good line stays intact.
fn noise() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>().prop_filter("no line start", |b| *b != b'$'), 0..40)
}

proptest! {
    #![proptest_config(ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct("tests/serial_stream.proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn every_good_line_survives_noise_and_chunking(
        items in proptest::collection::vec((report(), noise()), 1..20),
        chunk in 1usize..64,
    ) {
        let mut stream = Vec::new();
        for (r, n) in &items {
            stream.extend_from_slice(&n.clone());
            stream.extend_from_slice(r.to_line().as_bytes());
        }
        let mut framer = Framer::default();
        let got: Vec<SerialReport> = stream
            .chunks(chunk)
            .flat_map(|c| framer.push(c).collect::<Vec<_>>())
            .filter_map(Result::ok)
            .collect();
        let want: Vec<SerialReport> = items.into_iter().map(|(r, _)| r).collect();
        prop_assert_eq!(framer.counters().reports, want.len() as u64);
        prop_assert_eq!(got, want);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut framer = Framer::default();
        let n = framer.push(&bytes).count() as u64;
        let c = framer.counters();
        prop_assert_eq!(n, c.reports + c.bad_lines + c.oversized_lines + c.partial_lines);
        let _ = parse_line(&bytes);
    }
}
