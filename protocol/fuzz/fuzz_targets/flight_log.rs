//! The flight-log reader on arbitrary bytes: never panics, and every record it accepts is
//! written back into a line that reads the same.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ultraspot_protocol::log::{LogReader, LogWriter};

fuzz_target!(|data: &[u8]| {
    for record in LogReader::new(data).flatten() {
        let mut writer = LogWriter::new(Vec::new());
        writer.write(&record).expect("an accepted record is writable");
        let line = writer.into_inner();
        let again: Vec<_> = LogReader::new(line.as_slice()).collect();
        assert_eq!(again.len(), 1);
        assert_eq!(again[0].as_ref().expect("re-read"), &record);
    }
});
