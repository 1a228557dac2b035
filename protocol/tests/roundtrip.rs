//! Every message survives encode → decode unchanged, in both wire formats, and every encoded
//! message also passes the decoder's range checks.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use ultraspot_protocol::{Message, WireFormat, decode, encode};

#[track_caller]
fn round_trips<M: Message + PartialEq + std::fmt::Debug>(msg: &M) {
    for format in [WireFormat::Postcard, WireFormat::Json] {
        let bytes = encode(msg, format).unwrap_or_else(|e| panic!("{format:?} encode: {e}"));
        let back: M = decode(&bytes, format).unwrap_or_else(|e| panic!("{format:?} decode: {e}"));
        assert_eq!(&back, msg, "{format:?}");
    }
}

proptest! {
    // Failing cases are kept next to this file and replayed first on every run.
    #![proptest_config(ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct("tests/roundtrip.proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    #[test] fn pose_round_trips(m in pose()) { round_trips(&m) }
    #[test] fn wiwi_sample_round_trips(m in wiwi()) { round_trips(&m) }
    #[test] fn spot_announcement_round_trips(m in spot()) { round_trips(&m) }
    #[test] fn estimate_round_trips(m in estimate()) { round_trips(&m) }
    #[test] fn plan_round_trips(m in plan()) { round_trips(&m) }
    #[test] fn schedule_request_round_trips(m in request()) { round_trips(&m) }
    #[test] fn schedule_reply_round_trips(m in reply()) { round_trips(&m) }
    #[test] fn trigger_event_round_trips(m in trigger()) { round_trips(&m) }
    #[test] fn guidance_round_trips(m in guidance()) { round_trips(&m) }
    #[test] fn devices_round_trips(m in devices()) { round_trips(&m) }

    /// Decoders never panic, whatever the bytes.
    #[test]
    fn decoding_garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        for format in [WireFormat::Postcard, WireFormat::Json] {
            let _ = decode::<ultraspot_protocol::Plan>(&bytes, format);
            let _ = decode::<ultraspot_protocol::ScheduleRequest>(&bytes, format);
            let _ = decode::<ultraspot_protocol::SpotAnnouncement>(&bytes, format);
        }
    }

    /// Every strict prefix of a postcard message is rejected, never mis-decoded.
    #[test]
    fn truncation_is_always_detected(m in request()) {
        let bytes = encode(&m, WireFormat::Postcard).unwrap();
        for len in 0..bytes.len() {
            prop_assert!(decode::<ultraspot_protocol::ScheduleRequest>(&bytes[..len], WireFormat::Postcard).is_err());
        }
    }
}
