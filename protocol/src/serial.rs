//! The serial line formats (SPEC §6): Wi-Wi reports in, STSU trigger commands out.
//!
//! ```text
//! $WIWI,<dev>,<seq>,<t_ns>,<phase_rad>,<rssi_dbm>*HH\r\n
//! $STSU,ON|OFF,<schedule>,<t_ns>*HH\r\n
//! ```
//!
//! ASCII, at most [`MAX_LINE_BYTES`] bytes including the line end, `HH` the NMEA checksum: the
//! XOR of every byte between `$` and `*`, as two hex digits. A serial port delivers whatever
//! the wire carried, so [`Framer`] cuts a byte stream into lines and survives garbage, partial
//! lines, overlong lines and binary noise, counting each kind of loss.

use crate::ids::{DeviceId, ScheduleId, UavId};
use crate::messages::{TriggerEdge, WiWiSample};
use crate::time::CommonTime;
use crate::validate::{self, InvalidField};

/// Longest line accepted, in bytes, including the `\r\n` line end.
pub const MAX_LINE_BYTES: usize = 128;

/// One Wi-Wi report as it arrives on the serial line.
#[derive(Debug, Clone, PartialEq)]
pub struct SerialReport {
    pub device: DeviceId,
    pub seq: u32,
    pub time: CommonTime,
    /// Carrier phase, rad, (−π, π].
    pub phase_rad: f64,
    /// dBm, −130…0.
    pub rssi_dbm: f64,
}

impl SerialReport {
    /// The report as a wire sample of the device carried by `uav`, locked to `peer`'s master.
    pub fn into_sample(self, uav: UavId, peer: UavId) -> WiWiSample {
        WiWiSample {
            uav,
            device: self.device,
            peer,
            seq: self.seq,
            time: self.time,
            phase_rad: self.phase_rad,
            rssi_dbm: self.rssi_dbm,
        }
    }

    /// The line a device would send, with checksum and `\r\n`. Floats are written in their
    /// shortest exact form, so [`parse_line`] gives back the same values.
    pub fn to_line(&self) -> String {
        framed(&format!(
            "WIWI,{},{},{},{},{}",
            self.device,
            self.seq,
            self.time.as_nanos(),
            self.phase_rad,
            self.rssi_dbm
        ))
    }
}

/// The STSU board command for one trigger edge.
pub fn stsu_line(edge: TriggerEdge, schedule: &ScheduleId, at: CommonTime) -> String {
    let edge = match edge {
        TriggerEdge::On => "ON",
        TriggerEdge::Off => "OFF",
    };
    framed(&format!("STSU,{edge},{schedule},{}", at.as_nanos()))
}

fn framed(body: &str) -> String {
    format!("${body}*{:02X}\r\n", checksum(body.as_bytes()))
}

/// NMEA checksum: XOR of all bytes.
pub fn checksum(body: &[u8]) -> u8 {
    body.iter().fold(0, |acc, b| acc ^ b)
}

/// Why a line was not a valid report.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    #[error("line longer than {MAX_LINE_BYTES} bytes")]
    TooLong,
    #[error("line cut short by the start of another line")]
    Partial,
    #[error("line contains a byte that is not printable ASCII")]
    NotAscii,
    #[error("line does not start with '$'")]
    NoStart,
    #[error("line has no '*HH' checksum")]
    NoChecksum,
    #[error("checksum mismatch: line says {found}, content gives {computed:02X}")]
    BadChecksum { found: String, computed: u8 },
    #[error("not a WIWI report (sentence {0:?})")]
    OtherSentence(String),
    #[error("expected 6 fields (WIWI,dev,seq,t_ns,phase_rad,rssi_dbm), found {0}")]
    FieldCount(usize),
    #[error("field `{field}` is not a valid {expected}: {text:?}")]
    BadField { field: &'static str, expected: &'static str, text: String },
    #[error(transparent)]
    Invalid(#[from] InvalidField),
}

/// Parses one line, with or without its `\r\n` line end.
pub fn parse_line(line: &[u8]) -> Result<SerialReport, LineError> {
    if line.len() > MAX_LINE_BYTES {
        return Err(LineError::TooLong);
    }
    let line = line.strip_suffix(b"\n").unwrap_or(line);
    let line = line.strip_suffix(b"\r").unwrap_or(line);
    if !line.iter().all(|b| (0x20..0x7f).contains(b)) {
        return Err(LineError::NotAscii);
    }
    let body = line.strip_prefix(b"$").ok_or(LineError::NoStart)?;
    let star = body.iter().rposition(|&b| b == b'*').ok_or(LineError::NoChecksum)?;
    let (content, sum) = (&body[..star], &body[star + 1..]);
    // Printable ASCII only past this point, so these byte slices are valid UTF-8.
    let text = |bytes: &[u8]| String::from_utf8_lossy(bytes).into_owned();
    let computed = checksum(content);
    let found =
        std::str::from_utf8(sum).ok().filter(|s| s.len() == 2).and_then(|s| u8::from_str_radix(s, 16).ok());
    if found != Some(computed) {
        return Err(LineError::BadChecksum { found: text(sum), computed });
    }
    let content = std::str::from_utf8(content).map_err(|_| LineError::NotAscii)?;
    let fields: Vec<&str> = content.split(',').collect();
    if fields[0] != "WIWI" {
        return Err(LineError::OtherSentence(fields[0].to_owned()));
    }
    let [_, dev, seq, t_ns, phase, rssi] = fields.as_slice() else {
        return Err(LineError::FieldCount(fields.len()));
    };
    let bad = |field, expected, text: &str| LineError::BadField { field, expected, text: text.to_owned() };
    let device = DeviceId::new(*dev).map_err(|_| bad("dev", "device id", dev))?;
    let seq = seq.parse::<u32>().map_err(|_| bad("seq", "sequence number", seq))?;
    let time = CommonTime(t_ns.parse::<i64>().map_err(|_| bad("t_ns", "integer nanosecond time", t_ns))?);
    let phase_rad = phase.parse::<f64>().map_err(|_| bad("phase_rad", "number", phase))?;
    let rssi_dbm = rssi.parse::<f64>().map_err(|_| bad("rssi_dbm", "number", rssi))?;
    validate::time("t_ns", time)?;
    validate::phase("phase_rad", phase_rad)?;
    validate::rssi("rssi_dbm", rssi_dbm)?;
    Ok(SerialReport { device, seq, time, phase_rad, rssi_dbm })
}

/// What the framer has seen so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FramerCounters {
    /// Lines that parsed into a report.
    pub reports: u64,
    /// Complete lines that did not parse (checksum, fields, ranges, noise inside the line).
    pub bad_lines: u64,
    /// Lines longer than [`MAX_LINE_BYTES`].
    pub oversized_lines: u64,
    /// Lines cut short by the next `$`.
    pub partial_lines: u64,
    /// Bytes outside any line (before a `$`), such as boot messages or noise.
    pub garbage_bytes: u64,
}

/// What one line of the stream turned into.
pub type FrameResult = Result<SerialReport, LineError>;

/// Cuts a serial byte stream into reports. Sans-I/O: feed it what the port read.
///
/// ```
/// # use ultraspot_protocol::serial::Framer;
/// let mut framer = Framer::default();
/// let line = b"noise$WIWI,fl,7,1000,0.5,-60*10\r\n";
/// let reports: Vec<_> = framer.push(line).collect();
/// assert_eq!(reports.len(), 1);
/// assert_eq!(framer.counters().garbage_bytes, 5);
/// ```
#[derive(Debug, Clone)]
pub struct Framer {
    line: [u8; MAX_LINE_BYTES],
    len: usize,
    in_line: bool,
    counters: FramerCounters,
}

impl Default for Framer {
    fn default() -> Self {
        Framer { line: [0; MAX_LINE_BYTES], len: 0, in_line: false, counters: FramerCounters::default() }
    }
}

impl Framer {
    /// Feeds `data`; the iterator yields one result per line that ends (or breaks) in it. A
    /// line split across calls is completed by a later call.
    pub fn push<'a>(&'a mut self, data: &'a [u8]) -> Frames<'a> {
        Frames { framer: self, data }
    }

    pub fn counters(&self) -> FramerCounters {
        self.counters
    }

    /// Forgets a half-received line, e.g. after the port was closed and reopened.
    pub fn reset_line(&mut self) {
        if self.in_line {
            self.counters.partial_lines += 1;
        }
        self.in_line = false;
        self.len = 0;
    }

    fn step(&mut self, byte: u8) -> Option<FrameResult> {
        if !self.in_line {
            if byte == b'$' {
                self.start_line();
            } else {
                self.counters.garbage_bytes += 1;
            }
            return None;
        }
        if byte == b'$' {
            // A new line starts before this one ended: the old one lost its end on the wire.
            self.counters.partial_lines += 1;
            self.start_line();
            return Some(Err(LineError::Partial));
        }
        if self.len == MAX_LINE_BYTES {
            self.counters.oversized_lines += 1;
            self.in_line = false;
            self.len = 0;
            return Some(Err(LineError::TooLong));
        }
        self.line[self.len] = byte;
        self.len += 1;
        if byte != b'\n' {
            return None;
        }
        self.in_line = false;
        let result = parse_line(&self.line[..self.len]);
        self.len = 0;
        match &result {
            Ok(_) => self.counters.reports += 1,
            Err(_) => self.counters.bad_lines += 1,
        }
        Some(result)
    }

    fn start_line(&mut self) {
        self.line[0] = b'$';
        self.len = 1;
        self.in_line = true;
    }
}

/// The results of one [`Framer::push`].
pub struct Frames<'a> {
    framer: &'a mut Framer,
    data: &'a [u8],
}

impl Iterator for Frames<'_> {
    type Item = FrameResult;
    fn next(&mut self) -> Option<FrameResult> {
        while let Some((&byte, rest)) = self.data.split_first() {
            self.data = rest;
            if let Some(result) = self.framer.step(byte) {
                return Some(result);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> SerialReport {
        SerialReport {
            device: DeviceId::new("fl").unwrap(),
            seq: 7,
            time: CommonTime(1000),
            phase_rad: 0.5,
            rssi_dbm: -60.0,
        }
    }

    #[test]
    fn formats_with_the_nmea_checksum() {
        // XOR of the bytes of "WIWI,fl,7,1000,0.5,-60" is 0x10 (checked with Python's
        // functools.reduce over the bytes).
        assert_eq!(report().to_line(), "$WIWI,fl,7,1000,0.5,-60*10\r\n");
        assert_eq!(parse_line(report().to_line().as_bytes()), Ok(report()));
    }

    #[test]
    fn stsu_line_has_its_checksum() {
        let line = stsu_line(TriggerEdge::On, &ScheduleId::new("s1").unwrap(), CommonTime(42));
        assert!(line.starts_with("$STSU,ON,s1,42*"), "{line}");
        assert_eq!(line[line.len() - 4..line.len() - 2], format!("{:02X}", checksum(b"STSU,ON,s1,42")));
    }

    #[test]
    fn rejects_each_kind_of_bad_line() {
        let framed_bytes = |body: &str| framed(body).into_bytes();
        type Expect = fn(&LineError) -> bool;
        let cases: Vec<(Vec<u8>, Expect)> = vec![
            (b"$WIWI,fl,7,1000,0.5,-60*11\r\n".to_vec(), |e| matches!(e, LineError::BadChecksum { .. })),
            (b"$WIWI,fl,7,1000,0.5,-60*1\r\n".to_vec(), |e| matches!(e, LineError::BadChecksum { .. })),
            (b"$WIWI,fl,7,1000,0.5,-60\r\n".to_vec(), |e| matches!(e, LineError::NoChecksum)),
            (b"WIWI,fl,7,1000,0.5,-60*10\r\n".to_vec(), |e| matches!(e, LineError::NoStart)),
            (framed_bytes("GPGGA,1"), |e| matches!(e, LineError::OtherSentence(_))),
            (framed_bytes("WIWI,fl,7,1000,0.5"), |e| matches!(e, LineError::FieldCount(5))),
            (framed_bytes("WIWI,fl,7,1000,0.5,-60,1"), |e| matches!(e, LineError::FieldCount(7))),
            (framed_bytes("WIWI,fl,x,1000,0.5,-60"), |e| {
                matches!(e, LineError::BadField { field: "seq", .. })
            }),
            (framed_bytes("WIWI,f/l,1,1000,0.5,-60"), |e| {
                matches!(e, LineError::BadField { field: "dev", .. })
            }),
            (framed_bytes("WIWI,fl,1,1.5,0.5,-60"), |e| {
                matches!(e, LineError::BadField { field: "t_ns", .. })
            }),
            (b"$WIWI,fl,7,1000,0.5,-60\x00*10".to_vec(), |e| matches!(e, LineError::NotAscii)),
            (vec![b'$'; MAX_LINE_BYTES + 1], |e| matches!(e, LineError::TooLong)),
            (
                framed_bytes("WIWI,fl,7,1000,3.5,-60"),
                |e| matches!(e, LineError::Invalid(f) if f.field == "phase_rad"),
            ),
            (
                framed_bytes("WIWI,fl,7,1000,NaN,-60"),
                |e| matches!(e, LineError::Invalid(f) if f.field == "phase_rad"),
            ),
            (
                framed_bytes("WIWI,fl,7,1000,0.1,12"),
                |e| matches!(e, LineError::Invalid(f) if f.field == "rssi_dbm"),
            ),
            (
                framed_bytes("WIWI,fl,7,-5,0.1,-60"),
                |e| matches!(e, LineError::Invalid(f) if f.field == "t_ns"),
            ),
        ];
        for (line, check) in cases {
            let err = parse_line(&line).unwrap_err();
            assert!(check(&err), "{:?} gave {err:?}", String::from_utf8_lossy(&line));
        }
    }

    #[test]
    fn framer_survives_noise_partial_and_oversized_lines() {
        let good = report().to_line();
        let mut stream = Vec::new();
        stream.extend_from_slice(b"\xff\x00boot v1.2\r\n");
        stream.extend_from_slice(good.as_bytes());
        stream.extend_from_slice(b"$WIWI,fl,8,10"); // cut short by the next line
        stream.extend_from_slice(good.as_bytes());
        stream.push(b'$');
        stream.extend_from_slice(&[b'A'; 200]);
        stream.extend_from_slice(b"\r\n");
        stream.extend_from_slice(good.as_bytes());
        let mut framer = Framer::default();
        // Feed in awkward pieces to exercise lines split across reads.
        let results: Vec<FrameResult> =
            stream.chunks(7).flat_map(|c| framer.push(c).collect::<Vec<_>>()).collect();
        let oks = results.iter().filter(|r| r.is_ok()).count();
        assert_eq!(oks, 3);
        assert_eq!(
            framer.counters(),
            FramerCounters {
                reports: 3,
                bad_lines: 0,
                oversized_lines: 1,
                partial_lines: 1,
                // The boot banner (13 bytes), then what follows the oversized line's first
                // MAX_LINE_BYTES bytes ('$' and 127 'A' buffered, one more 'A' overflowing):
                // 200 - 128 'A' and its line end.
                garbage_bytes: 13 + (200 - MAX_LINE_BYTES) as u64 + 2,
            }
        );
    }
}
