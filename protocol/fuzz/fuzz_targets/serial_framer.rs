//! The serial framer on arbitrary bytes in arbitrary chunks: never panics, accounts for every
//! line it reports, and every report it yields formats back into a line that parses the same.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ultraspot_protocol::serial::{Framer, parse_line};

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, data)) = data.split_first() else { return };
    let mut framer = Framer::default();
    let mut events = 0u64;
    for piece in data.chunks(usize::from(chunk).max(1)) {
        for result in framer.push(piece) {
            events += 1;
            if let Ok(report) = result {
                assert_eq!(parse_line(report.to_line().as_bytes()), Ok(report));
            }
        }
    }
    let c = framer.counters();
    assert_eq!(events, c.reports + c.bad_lines + c.oversized_lines + c.partial_lines);
});
