//! Every decoder, both formats, on arbitrary bytes: must return, never panic; and whatever
//! decodes must re-encode and decode to the same value.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ultraspot_protocol::*;

fn check<M: Message + PartialEq + std::fmt::Debug>(data: &[u8]) {
    for format in [WireFormat::Postcard, WireFormat::Json] {
        if let Ok(msg) = decode::<M>(data, format) {
            let bytes = encode(&msg, format).expect("a decoded message re-encodes");
            let again: M = decode(&bytes, format).expect("a re-encoded message decodes");
            assert_eq!(again, msg);
        }
    }
}

fuzz_target!(|data: &[u8]| {
    check::<Pose>(data);
    check::<WiWiSample>(data);
    check::<SpotAnnouncement>(data);
    check::<Estimate>(data);
    check::<Plan>(data);
    check::<ScheduleRequest>(data);
    check::<ScheduleReply>(data);
    check::<TriggerEvent>(data);
    check::<Guidance>(data);
    check::<Devices>(data);
    check::<signed::Signed>(data);
});
