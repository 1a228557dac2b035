//! MAVLink 2 framing, sans I/O: bytes in, checked frames out, every loss counted.
//!
//! ```text
//! 0xFD len incompat compat seq sysid compid msgid[3] payload[len] crc[2] (signature[13])
//! ```
//!
//! The `mavlink` crate's readers resynchronise silently; an agent on a drone must be able to
//! say how many frames a noisy serial line or a wrong signing key cost, so the framing is done
//! here and the crate only checks the CRC extra byte and decodes payloads. A candidate whose
//! checksum fails is retried from its second byte, so a frame hidden behind a stray `0xFD`
//! is not lost.

use std::collections::HashMap;

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message as _, calculate_crc};
use ultraspot_protocol::CommonTime;

const STX_V2: u8 = 0xFD;
const STX_V1: u8 = 0xFE;
/// STX, length, incompat flags, compat flags, sequence, system, component, 3-byte message id.
const V2_HEADER: usize = 10;
/// STX, length, sequence, system, component, message id.
const V1_HEADER: usize = 6;
const CHECKSUM: usize = 2;
/// Link id, 6-byte timestamp, 6-byte signature.
const SIGNATURE: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;
/// Signing timestamps count 10 µs units from 2015-01-01T00:00:00Z.
const SIGNING_EPOCH_UNIX_NS: i64 = 1_420_070_400_000_000_000;
const SIGNING_TICK_NS: i64 = 10_000;
/// A new signed stream may start at most this far behind the local clock, in signing ticks
/// (one minute, as the MAVLink signing guide asks): older frames are replays.
const NEW_STREAM_WINDOW_TICKS: u64 = 60 * 100_000;

/// A MAVLink 2 signing key and the replay state of the streams it has verified. Its `Debug`
/// leaves the key out: configurations and link states end up in logs.
#[derive(Clone)]
pub struct Signing {
    key: [u8; 32],
    /// Link id stamped on the frames this agent signs.
    link_id: u8,
    /// Last accepted timestamp per (link id, system, component).
    streams: HashMap<(u8, u32, u8), u64>,
    /// Last timestamp this agent signed with.
    last_sent: u64,
}

impl std::fmt::Debug for Signing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Signing")
            .field("key", &"<redacted>")
            .field("link_id", &self.link_id)
            .field("streams", &self.streams)
            .field("last_sent", &self.last_sent)
            .finish()
    }
}

impl Signing {
    pub fn new(key: [u8; 32], link_id: u8) -> Signing {
        Signing { key, link_id, streams: HashMap::new(), last_sent: 0 }
    }

    /// Parses a key written as 64 hexadecimal digits (surrounding whitespace ignored).
    pub fn parse_key(text: &str) -> Option<[u8; 32]> {
        let text = text.trim();
        if text.len() != 64 || !text.is_ascii() {
            return None;
        }
        let mut key = [0u8; 32];
        for (i, byte) in key.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(key)
    }

    fn ticks(now: CommonTime) -> u64 {
        u64::try_from((now.0 - SIGNING_EPOCH_UNIX_NS) / SIGNING_TICK_NS).unwrap_or(0)
    }

    /// Whether a signed frame carries this key's signature and a timestamp newer than its
    /// stream's last (or, for a new stream, no more than a minute old).
    fn verify(&mut self, raw: &MAVLinkV2MessageRaw, now: CommonTime) -> bool {
        let mut signature = [0u8; 6];
        raw.calculate_signature(&self.key, &mut signature);
        if signature != raw.signature_value() {
            return false;
        }
        let timestamp = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        let fresh = match self.streams.get(&stream) {
            Some(&last) => timestamp > last,
            None => timestamp + NEW_STREAM_WINDOW_TICKS >= Self::ticks(now),
        };
        if fresh {
            self.streams.insert(stream, timestamp);
        }
        fresh
    }

    /// Signs a frame serialised with the signed flag set; timestamps strictly increase.
    fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw, now: CommonTime) {
        self.last_sent = Self::ticks(now).max(self.last_sent + 1);
        *raw.signature_link_id_mut() = self.link_id;
        raw.signature_timestamp_bytes_mut().copy_from_slice(&self.last_sent.to_le_bytes()[..6]);
        let mut signature = [0u8; 6];
        raw.calculate_signature(&self.key, &mut signature);
        raw.signature_value_mut().copy_from_slice(&signature);
    }
}

/// What the framer has seen; every byte that did not become a frame is in one of these.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameCounters {
    /// Frames accepted and decoded.
    pub frames: u64,
    /// Candidates that are not frames: bad checksum, unknown incompatibility flags, or a
    /// payload the common dialect refuses (an enum value it does not define).
    pub malformed: u64,
    /// Well-formed frames of messages outside the common dialect (autopilot-specific ones),
    /// skipped whole because their checksum cannot be checked.
    pub unknown_messages: u64,
    /// Valid MAVLink 1 frames: skipped, the agent speaks MAVLink 2 only.
    pub mavlink1: u64,
    /// Frames without a signature while a signing key is configured.
    pub unsigned: u64,
    /// Signed frames with another key's signature or a replayed timestamp.
    pub bad_signatures: u64,
    /// Datagrams that ended inside a frame.
    pub truncated: u64,
    /// Bytes before any frame marker.
    pub garbage_bytes: u64,
}

/// One accepted frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub header: MavHeader,
    pub message: MavMessage,
}

/// Cuts a byte stream (a serial line) or datagrams (UDP) into checked frames.
#[derive(Debug, Default)]
pub struct Framer {
    buffer: Vec<u8>,
    signing: Option<Signing>,
    counters: FrameCounters,
}

/// Bytes of one maximal frame; the buffer never needs more than two.
const MAX_FRAME: usize = V2_HEADER + 255 + CHECKSUM + SIGNATURE;

impl Framer {
    /// A framer that, with `signing`, accepts only frames signed with its key.
    pub fn new(signing: Option<Signing>) -> Framer {
        Framer { buffer: Vec::with_capacity(2 * MAX_FRAME), signing, counters: FrameCounters::default() }
    }

    pub fn counters(&self) -> FrameCounters {
        self.counters
    }

    /// Whether frames are signed and only signed ones accepted.
    pub fn signs(&self) -> bool {
        self.signing.is_some()
    }

    /// Adds received bytes; take the frames with [`Framer::next_frame`].
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Ends a datagram: what is left of it cannot be completed by the next one.
    pub fn end_datagram(&mut self) {
        if !self.buffer.is_empty() {
            self.counters.truncated += 1;
            self.buffer.clear();
        }
    }

    /// The next complete frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self, now: CommonTime) -> Option<Frame> {
        loop {
            let start = self.buffer.iter().position(|&b| b == STX_V2 || b == STX_V1);
            let skipped = start.unwrap_or(self.buffer.len());
            self.counters.garbage_bytes += skipped as u64;
            self.buffer.drain(..skipped);
            let step = match self.buffer.first() {
                None => return None,
                Some(&STX_V1) => self.check_v1()?,
                Some(_) => self.check_v2(now)?,
            };
            match step {
                Step::Frame(frame, len) => {
                    self.buffer.drain(..len);
                    self.counters.frames += 1;
                    return Some(*frame);
                }
                Step::Skip(len) => {
                    self.buffer.drain(..len);
                }
            }
        }
    }

    /// A MAVLink 1 candidate at the buffer's start; `None` while incomplete.
    fn check_v1(&mut self) -> Option<Step> {
        let len = V1_HEADER + usize::from(*self.buffer.get(1)?) + CHECKSUM;
        let frame = self.buffer.get(..len)?;
        let extra = MavMessage::extra_crc(u32::from(frame[5]));
        if checksum_ok(frame, len - CHECKSUM, extra) {
            self.counters.mavlink1 += 1;
            Some(Step::Skip(len))
        } else {
            self.counters.malformed += 1;
            Some(Step::Skip(1))
        }
    }

    /// A MAVLink 2 candidate at the buffer's start; `None` while incomplete.
    fn check_v2(&mut self, now: CommonTime) -> Option<Step> {
        let header = self.buffer.get(..V2_HEADER)?;
        let payload_len = usize::from(header[1]);
        let flags = header[2];
        if flags & !IFLAG_SIGNED != 0 {
            self.counters.malformed += 1;
            return Some(Step::Skip(1));
        }
        let signed = flags & IFLAG_SIGNED != 0;
        let checksum_at = V2_HEADER + payload_len;
        let len = checksum_at + CHECKSUM + if signed { SIGNATURE } else { 0 };
        let frame = self.buffer.get(..len)?;
        let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        if MavMessage::default_message_from_id(id).is_none() {
            self.counters.unknown_messages += 1;
            return Some(Step::Skip(len));
        }
        if !checksum_ok(frame, checksum_at, MavMessage::extra_crc(id)) {
            self.counters.malformed += 1;
            return Some(Step::Skip(1));
        }
        if let Some(signing) = &mut self.signing {
            if !signed {
                self.counters.unsigned += 1;
                return Some(Step::Skip(len));
            }
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.as_mut_slice()[..len].copy_from_slice(frame);
            if !signing.verify(&raw, now) {
                self.counters.bad_signatures += 1;
                return Some(Step::Skip(len));
            }
        }
        let header = MavHeader { system_id: u32::from(frame[5]), component_id: frame[6], sequence: frame[4] };
        match MavMessage::parse(MavlinkVersion::V2, id, &frame[V2_HEADER..checksum_at]) {
            Ok(message) => Some(Step::Frame(Box::new(Frame { header, message }), len)),
            Err(_) => {
                self.counters.malformed += 1;
                Some(Step::Skip(len))
            }
        }
    }

    /// A MAVLink 2 frame of `message` from `header`, signed when the framer has a key.
    pub fn encode(&mut self, header: MavHeader, message: &MavMessage, now: CommonTime) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        match &mut self.signing {
            Some(signing) => {
                raw.serialize_message_for_signing(header, message);
                signing.sign(&mut raw, now);
            }
            None => raw.serialize_message(header, message),
        }
        raw.raw_bytes().to_vec()
    }
}

enum Step {
    /// A frame and its length in bytes (boxed: a common-dialect message is ~300 bytes).
    Frame(Box<Frame>, usize),
    /// Drop this many bytes and look again.
    Skip(usize),
}

/// Whether the little-endian checksum at `checksum_at` matches the bytes after the marker.
fn checksum_ok(frame: &[u8], checksum_at: usize, extra_crc: u8) -> bool {
    let expected = u16::from_le_bytes([frame[checksum_at], frame[checksum_at + 1]]);
    calculate_crc(&frame[1..checksum_at], extra_crc) == expected
}

#[cfg(test)]
mod tests {
    use mavlink::dialects::common::{HEARTBEAT_DATA, TIMESYNC_DATA};

    use super::*;

    /// 2026-01-01T00:00:00Z.
    const NOW: CommonTime = CommonTime(1_767_225_600_000_000_000);
    const KEY: [u8; 32] = [7; 32];

    fn header() -> MavHeader {
        MavHeader { system_id: 1, component_id: 1, sequence: 9 }
    }

    fn timesync(tc1: i64) -> MavMessage {
        MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1: 42 })
    }

    fn frames(framer: &mut Framer) -> Vec<Frame> {
        std::iter::from_fn(|| framer.next_frame(NOW)).collect()
    }

    #[test]
    fn a_frame_split_anywhere_comes_out_once_after_its_last_byte() {
        let bytes = Framer::new(None).encode(header(), &timesync(5), NOW);
        for cut in 1..bytes.len() {
            let mut framer = Framer::new(None);
            framer.push(&bytes[..cut]);
            assert_eq!(framer.next_frame(NOW), None, "cut at {cut}");
            framer.push(&bytes[cut..]);
            assert_eq!(frames(&mut framer), vec![Frame { header: header(), message: timesync(5) }]);
        }
    }

    #[test]
    fn garbage_a_corrupt_frame_and_a_truncated_datagram_are_counted_and_the_good_frame_kept() {
        let mut encoder = Framer::new(None);
        let good = encoder.encode(header(), &timesync(1), NOW);
        let mut corrupt = encoder.encode(header(), &timesync(2), NOW);
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0xFF;
        let mut framer = Framer::new(None);
        framer.push(b"xyz");
        framer.push(&corrupt);
        framer.push(&good);
        framer.push(&good[..5]);
        assert_eq!(frames(&mut framer).len(), 1);
        framer.end_datagram();
        let c = framer.counters();
        assert_eq!((c.frames, c.malformed, c.truncated), (1, 1, 1));
        // 3 bytes of text, then the corrupt frame's 21 bytes after its marker, which hold no
        // other marker.
        assert_eq!(c.garbage_bytes, 3 + corrupt.len() as u64 - 1);
    }

    #[test]
    fn with_a_key_only_frames_signed_with_it_and_not_replayed_pass() {
        let mut ours = Framer::new(Some(Signing::new(KEY, 0)));
        let mut theirs = Framer::new(Some(Signing::new([8; 32], 0)));
        let signed = ours.encode(header(), &timesync(1), NOW);
        let unsigned = Framer::new(None).encode(header(), &timesync(2), NOW);
        let other_key = theirs.encode(header(), &timesync(3), NOW);
        let mut framer = Framer::new(Some(Signing::new(KEY, 0)));
        for bytes in [&signed, &unsigned, &other_key, &signed] {
            framer.push(bytes);
        }
        let got = frames(&mut framer);
        assert_eq!(got.iter().map(|f| f.message.clone()).collect::<Vec<_>>(), vec![timesync(1)]);
        let c = framer.counters();
        // The second copy of the signed frame is a replay: its timestamp is not newer.
        assert_eq!((c.frames, c.unsigned, c.bad_signatures), (1, 1, 2));
    }

    #[test]
    fn a_new_signed_stream_older_than_a_minute_is_a_replay() {
        let mut sender = Framer::new(Some(Signing::new(KEY, 0)));
        let old = sender.encode(header(), &timesync(1), NOW);
        let mut framer = Framer::new(Some(Signing::new(KEY, 0)));
        framer.push(&old);
        assert_eq!(framer.next_frame(CommonTime(NOW.0 + 61_000_000_000)), None);
        assert_eq!(framer.counters().bad_signatures, 1);
    }

    #[test]
    fn mavlink1_and_unknown_messages_are_skipped_whole() {
        // HEARTBEAT as MAVLink 1: 9-byte payload, id 0, CRC extra 50.
        let mut v1 = vec![STX_V1, 9, 0, 1, 1, 0];
        v1.extend(HEARTBEAT_DATA::DEFAULT.custom_mode.to_le_bytes());
        v1.extend([2, 3, 0x81, 4, 3]);
        let crc = calculate_crc(&v1[1..], 50);
        v1.extend(crc.to_le_bytes());
        // Message id 0x00BEEF is in no dialect; payload "hi" and a checksum that cannot be checked.
        let unknown = [STX_V2, 2, 0, 0, 0, 1, 1, 0xEF, 0xBE, 0x00, b'h', b'i', 0, 0];
        let mut framer = Framer::new(None);
        framer.push(&v1);
        framer.push(&unknown);
        framer.push(&Framer::new(None).encode(header(), &timesync(1), NOW));
        assert_eq!(frames(&mut framer).len(), 1);
        let c = framer.counters();
        assert_eq!((c.mavlink1, c.unknown_messages, c.malformed, c.garbage_bytes), (1, 1, 0, 0));
    }

    #[test]
    fn keys_are_64_hex_digits() {
        let hex = "00".repeat(31) + "ff\n";
        assert_eq!(Signing::parse_key(&hex).map(|k| k[31]), Some(0xFF));
        assert_eq!(Signing::parse_key("abc"), None);
        assert_eq!(Signing::parse_key(&"zz".repeat(32)), None);
    }
}
