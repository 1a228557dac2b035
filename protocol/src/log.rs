//! The JSON Lines flight log (SPEC §6): one record per line, tagged by `"type"`.
//!
//! ```text
//! {"type":"meta","version":1,"lambda_m":0.32587,"origin":{"lat_deg":..,"lon_deg":..,"alt_m":..},"uavs":["a","b"],"devices":[..]}
//! {"type":"pose", ..Pose fields..}
//! {"type":"gnss","uav":"b","time":..,"lat_deg":..,"lon_deg":..,"alt_m":..,"fix":"rtk"}
//! {"type":"wiwi", ..WiWiSample fields..}
//! {"type":"spot", ..SpotAnnouncement fields..}
//! {"type":"truth","uav":"b","spot":{"owner":"a","spot":"s1"},"entry_time":..,"exit_time":..}
//! ```
//!
//! An agent's own log (`ultraspot agent --log FILE`) holds, besides what it measured and
//! heard (its `pose`, `gnss` and `wiwi` records, its peers' `pose` records, the `spot`
//! announcements it heard), what it decided and did ([`crate::lifecycle`]):
//!
//! ```text
//! {"type":"estimate", ..Estimate fields..}
//! {"type":"schedule","uav":"b","time":..,"role":"visitor","event":"proposed","window":{..}}
//! {"type":"request","uav":"b","time":..,"owner":"a","kind":"commit","step":{..},"dropped":false}
//! {"type":"armed","uav":"b","time":..,"window":{..}}
//! {"type":"devices", ..Devices fields..}          (its own, and each peer's as heard)
//! {"type":"fired", ..TriggerEvent fields..}
//! {"type":"peer","uav":"b","time":..,"peer":"a","event":"lost"}
//! {"type":"summary", ..the agent's counters at its stop..}
//! ```
//!
//! `pose`, `wiwi` and `spot` records have exactly the fields of the JSON wire form of their
//! message (without `version`: the `meta` record versions the whole log). Unknown fields are
//! ignored so that logs from other tools load; every value gets the same range checks as on
//! the wire. Reading is streaming and every error carries its 1-based line number.

use std::io::{self, BufRead, Read, Write};

use serde::{Deserialize, Serialize};

use crate::geo::{BodyVector, Geodetic};
use crate::ids::{DeviceId, UavId};
use crate::lifecycle::{self, ArmedRecord, PeerRecord, RequestRecord, ScheduleRecord};
use crate::messages::{
    Devices, Estimate, FixKind, Message, Pose, SpotAnnouncement, SpotRef, TriggerEvent, WiWiSample,
};
use crate::time::CommonTime;
use crate::validate::{self, InvalidField, Validation, nested};

/// Version written in `meta` records; readers refuse higher ones.
pub const LOG_VERSION: u16 = 1;
/// Longest line a reader accepts, in bytes.
pub const MAX_LOG_LINE_BYTES: usize = 64 * 1024;
/// Most UAVs or devices a `meta` record may list.
pub const MAX_META_ENTRIES: usize = 1024;
/// Device id under which `meta` lists a UAV's Wi-Wi master.
pub const MASTER_DEVICE: &str = "master";
/// Device id under which `meta` lists a UAV's 60 GHz receiver when it is not at the body
/// centre (absent: at the centre).
pub const RECEIVER_DEVICE: &str = "receiver";

/// One record of a flight log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LogRecord {
    Meta(LogMeta),
    Pose(Pose),
    Gnss(GnssFix),
    Wiwi(WiWiSample),
    Spot(SpotAnnouncement),
    Truth(Truth),
    /// Where a UAV's Wi-Wi antennas sit, as its agent published it: an agent's log holds its
    /// peers' (a `meta` record written at start cannot).
    Devices(Devices),
    /// A prediction the agent published.
    Estimate(Estimate),
    Schedule(ScheduleRecord),
    Request(RequestRecord),
    Armed(ArmedRecord),
    /// A trigger edge that switched the radio.
    Fired(TriggerEvent),
    Peer(PeerRecord),
    /// The agent's counters when it stopped: a JSON object whose fields are the agent's run
    /// report (`ultraspot_agent::runtime::RunReport`), the last record of its log.
    Summary(serde_json::Value),
}

/// What a log is about. Usually the first record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMeta {
    pub version: u16,
    /// Wi-Wi carrier wavelength, m (≈ 0.3259 m at 920 MHz).
    pub lambda_m: f64,
    /// Geodetic origin of the ENU frame that positions are in.
    pub origin: Geodetic,
    pub uavs: Vec<UavId>,
    pub devices: Vec<DeviceMount>,
}

/// Where a Wi-Wi device sits on its UAV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceMount {
    pub uav: UavId,
    pub device: DeviceId,
    /// Offset of the antenna from the body centre, m, body frame.
    pub offset: BodyVector,
}

/// A satellite position fix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GnssFix {
    pub uav: UavId,
    pub time: CommonTime,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Altitude, m.
    pub alt_m: f64,
    pub fix: FixKind,
}

impl GnssFix {
    pub fn geodetic(&self) -> Geodetic {
        Geodetic::new(self.lat_deg, self.lon_deg, self.alt_m)
    }
}

/// Ground truth of one spot pass, for scoring only: never an input to an estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The visitor.
    pub uav: UavId,
    pub spot: SpotRef,
    pub entry_time: CommonTime,
    pub exit_time: CommonTime,
}

impl LogRecord {
    /// The UAV a record is about: the measuring UAV, the owner of a spot, the visitor of a
    /// truth, the agent that wrote an estimate, schedule, request, trigger, peer record;
    /// `None` for `meta` and `summary`.
    pub fn uav(&self) -> Option<&UavId> {
        match self {
            LogRecord::Meta(_) | LogRecord::Summary(_) => None,
            LogRecord::Devices(d) => Some(&d.uav),
            LogRecord::Pose(p) => Some(&p.uav),
            LogRecord::Gnss(g) => Some(&g.uav),
            LogRecord::Wiwi(w) => Some(&w.uav),
            LogRecord::Spot(s) => Some(&s.owner),
            LogRecord::Truth(t) => Some(&t.uav),
            LogRecord::Estimate(e) => Some(&e.uav),
            LogRecord::Schedule(r) => Some(&r.uav),
            LogRecord::Request(r) => Some(&r.uav),
            LogRecord::Armed(r) => Some(&r.uav),
            LogRecord::Fired(e) => Some(&e.uav),
            LogRecord::Peer(r) => Some(&r.uav),
        }
    }

    /// When the record happened, on the writer's common clock: the time of a measurement, an
    /// estimate or a decision, the actual instant of a fired trigger; `None` for `meta`,
    /// `spot`, `truth`, `devices` and `summary`.
    pub fn time(&self) -> Option<CommonTime> {
        match self {
            LogRecord::Meta(_)
            | LogRecord::Spot(_)
            | LogRecord::Truth(_)
            | LogRecord::Devices(_)
            | LogRecord::Summary(_) => None,
            LogRecord::Pose(p) => Some(p.time),
            LogRecord::Gnss(g) => Some(g.time),
            LogRecord::Wiwi(w) => Some(w.time),
            LogRecord::Estimate(e) => Some(e.time),
            LogRecord::Schedule(r) => Some(r.time),
            LogRecord::Request(r) => Some(r.time),
            LogRecord::Armed(r) => Some(r.time),
            LogRecord::Fired(e) => Some(e.actual_time),
            LogRecord::Peer(r) => Some(r.time),
        }
    }

    /// The same range checks as the wire decoders.
    pub fn validate(&self) -> Validation {
        match self {
            LogRecord::Meta(m) => {
                if m.version == 0 || m.version > LOG_VERSION {
                    return Err(InvalidField {
                        field: "version".into(),
                        problem: format!("is {}, this build reads log versions 1…{LOG_VERSION}", m.version),
                    });
                }
                validate::positive("lambda_m", m.lambda_m, "m")?;
                geodetic("origin", &m.origin)?;
                validate::max_len("uavs", m.uavs.len(), MAX_META_ENTRIES)?;
                validate::max_len("devices", m.devices.len(), MAX_META_ENTRIES)?;
                for (i, d) in m.devices.iter().enumerate() {
                    let field = format!("devices[{i}].offset");
                    validate::finite(&format!("{field}.forward"), d.offset.forward)?;
                    validate::finite(&format!("{field}.left"), d.offset.left)?;
                    validate::finite(&format!("{field}.up"), d.offset.up)?;
                }
                Ok(())
            }
            LogRecord::Pose(p) => p.validate(),
            LogRecord::Gnss(g) => {
                validate::time("time", g.time)?;
                geodetic("", &g.geodetic())
                    .map_err(|e| InvalidField { field: e.field.trim_start_matches('.').into(), ..e })
            }
            LogRecord::Wiwi(w) => w.validate(),
            LogRecord::Spot(s) => s.validate(),
            LogRecord::Truth(t) => validate::ordered("entry_time", t.entry_time, "exit_time", t.exit_time),
            LogRecord::Devices(d) => d.validate(),
            LogRecord::Estimate(e) => e.validate(),
            LogRecord::Schedule(r) => lifecycle::validate_schedule(r),
            LogRecord::Request(r) => lifecycle::validate_request(r),
            LogRecord::Armed(r) => lifecycle::validate_armed(r),
            LogRecord::Fired(e) => e.validate(),
            LogRecord::Peer(r) => lifecycle::validate_peer(r),
            LogRecord::Summary(value) if value.is_object() => Ok(()),
            LogRecord::Summary(_) => {
                Err(InvalidField { field: "(record)".into(), problem: "a summary must be an object".into() })
            }
        }
    }
}

fn geodetic(field: &str, g: &Geodetic) -> Validation {
    let f = |name: &str| format!("{field}.{name}");
    validate::in_range(&f("lat_deg"), g.lat_deg, -90.0, 90.0, "°")?;
    validate::in_range(&f("lon_deg"), g.lon_deg, -180.0, 180.0, "°")?;
    nested(field, validate::finite("alt_m", g.alt_m))
}

/// Why a log line was not read.
#[derive(Debug, thiserror::Error)]
#[error("line {line}: {kind}")]
pub struct LogError {
    /// 1-based line number.
    pub line: u64,
    pub kind: LogErrorKind,
}

#[derive(Debug, thiserror::Error)]
pub enum LogErrorKind {
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
    #[error("line longer than {MAX_LOG_LINE_BYTES} bytes")]
    TooLong,
    #[error("not valid UTF-8")]
    NotUtf8,
    #[error("malformed at field `{field}`: {detail}")]
    Malformed { field: String, detail: String },
    #[error(transparent)]
    Invalid(#[from] InvalidField),
}

/// Parses one log line (without its line end).
pub fn parse_record(line: &str) -> Result<LogRecord, LogErrorKind> {
    let mut de = serde_json::Deserializer::from_str(line);
    let record: LogRecord = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        LogErrorKind::Malformed {
            field: if field == "." { "(record)".into() } else { field },
            detail: e.into_inner().to_string(),
        }
    })?;
    de.end().map_err(|e| LogErrorKind::Malformed { field: "(record)".into(), detail: e.to_string() })?;
    record.validate()?;
    Ok(record)
}

/// Streams records from a JSON Lines log. Blank lines are skipped. After an error the reader
/// goes on with the next line, so a caller may skip bad records or stop at the first.
pub struct LogReader<R> {
    reader: R,
    line: u64,
    buf: Vec<u8>,
}

impl<R: BufRead> LogReader<R> {
    pub fn new(reader: R) -> Self {
        LogReader { reader, line: 0, buf: Vec::new() }
    }

    /// Line number of the last record returned.
    pub fn line(&self) -> u64 {
        self.line
    }

    fn read_line(&mut self) -> Result<bool, LogErrorKind> {
        self.buf.clear();
        let limit = MAX_LOG_LINE_BYTES as u64 + 1;
        let n = self.reader.by_ref().take(limit).read_until(b'\n', &mut self.buf)?;
        if n == 0 {
            return Ok(false);
        }
        if self.buf.last() != Some(&b'\n') && self.buf.len() as u64 == limit {
            // Skip the rest of the overlong line so the next call starts on a fresh one.
            loop {
                let chunk = self.reader.fill_buf()?;
                if chunk.is_empty() {
                    break;
                }
                match chunk.iter().position(|&b| b == b'\n') {
                    Some(i) => {
                        self.reader.consume(i + 1);
                        break;
                    }
                    None => {
                        let len = chunk.len();
                        self.reader.consume(len);
                    }
                }
            }
            return Err(LogErrorKind::TooLong);
        }
        Ok(true)
    }
}

impl<R: BufRead> Iterator for LogReader<R> {
    type Item = Result<LogRecord, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let read = self.read_line();
            self.line += 1;
            let line = self.line;
            match read {
                Ok(false) => return None,
                Ok(true) => {}
                Err(kind) => return Some(Err(LogError { line, kind })),
            }
            let Ok(text) = std::str::from_utf8(&self.buf) else {
                return Some(Err(LogError { line, kind: LogErrorKind::NotUtf8 }));
            };
            let text = text.trim();
            if text.is_empty() {
                continue;
            }
            return Some(parse_record(text).map_err(|kind| LogError { line, kind }));
        }
    }
}

/// Writes records as JSON Lines.
pub struct LogWriter<W> {
    writer: W,
}

impl<W: Write> LogWriter<W> {
    pub fn new(writer: W) -> Self {
        LogWriter { writer }
    }

    /// Writes one record and its line end. Refuses records a reader would reject.
    pub fn write(&mut self, record: &LogRecord) -> io::Result<()> {
        record.validate().map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
        serde_json::to_writer(&mut self.writer, record)?;
        self.writer.write_all(b"\n")
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.writer.flush()
    }

    pub fn into_inner(self) -> W {
        self.writer
    }
}
