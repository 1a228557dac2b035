//! Signed payloads: end-to-end authentication that survives routers.
//!
//! TLS protects one hop; a router in between sees, and could rewrite, every payload. A
//! [`Signed`] envelope carries the encoded message (the bytes [`crate::codec::encode`] made,
//! in the sample's wire format) with the sender's id, a per-sender counter, the common-clock
//! time it was signed and an ed25519 signature over all of them, the message kind and the key
//! expression it is put under (so a genuine payload re-put under another key, e.g. a spot moved
//! to another cell's key or a reply moved to another owner's, no longer verifies). It
//! travels as a message of its own, in the same wire format, with the Zenoh encoding
//! `<format>;ultraspot.signed` ([`signed_encoding`]).
//!
//! A receiver's [`Verifier`] holds the swarm's roster of public keys and, per sender and
//! message kind, a sliding replay window over counters (the RFC 4303 anti-replay window: the
//! newest counter seen and a bitmap of the [`REPLAY_WINDOW`] before it, so that reordering
//! across Zenoh's queues is tolerated but no counter is accepted twice). It refuses, with a
//! [`Rejection`]: an unsigned payload, a sender that is not the message's author, a sender
//! outside the roster, a time outside the configured skew, a bad signature, and a counter
//! already seen or older than the window. Nothing here reads a clock: `now` is an argument.
//!
//! What is signed (postcard of the tuple, so every field is length-prefixed and the bytes are
//! unambiguous): `("ultraspot/signed/v2", kind, key_expr, sender, counter, time, payload)`,
//! `key_expr` being the whole Zenoh key of the sample, query or reply, prefix included.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;

use ring::signature::{ED25519, Ed25519KeyPair, KeyPair, UnparsedPublicKey};
use serde::{Deserialize, Serialize};

use crate::codec::{self, DecodeError, EncodeError, WireFormat};
use crate::ids::UavId;
use crate::messages::Message;
use crate::time::CommonTime;
use crate::validate::{self, InvalidField, Validation};

/// The schema part of the Zenoh encoding of signed samples.
pub const SIGNED_SCHEMA: &str = "ultraspot.signed";
/// Length of an ed25519 signature, bytes.
pub const SIGNATURE_LEN: usize = 64;
/// Length of an ed25519 public key, bytes.
pub const PUBLIC_KEY_LEN: usize = 32;
/// How far behind the newest counter of a sender (per message kind) a late message is still
/// accepted, in counter steps.
pub const REPLAY_WINDOW: u64 = 64;
/// Most (sender, reason) pairs remembered for logging each one once; past it, no more first
/// reports, so a flood of invented sender ids cannot grow the verifier without bound.
pub const MAX_REPORTED_SENDERS: usize = 1024;

/// Separates these signatures from any other use of the same key.
const DOMAIN: &str = "ultraspot/signed/v2";

/// A message with its sender's signature.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Signed {
    pub sender: UavId,
    /// Strictly increasing per sender; a restarted sender continues above its old counters
    /// because it starts from its clock (see [`Signer::new`]).
    pub counter: u64,
    /// When the sender signed it, common clock.
    pub time: CommonTime,
    /// The message, encoded in the envelope's wire format.
    pub payload: Vec<u8>,
    /// ed25519 over the signed bytes (module docs), [`SIGNATURE_LEN`] bytes.
    pub signature: Vec<u8>,
}

impl Message for Signed {
    const KIND: &'static str = "signed";
    /// 2: the signature covers the key expression (version 1 envelopes, which did not, are
    /// refused with a version error rather than as bad signatures).
    const VERSION: u16 = 2;
    fn validate(&self) -> Validation {
        validate::time("time", self.time)?;
        if self.payload.is_empty() {
            return Err(InvalidField { field: "payload".into(), problem: "is empty".into() });
        }
        if self.signature.len() != SIGNATURE_LEN {
            return Err(InvalidField {
                field: "signature".into(),
                problem: format!(
                    "is {} bytes, an ed25519 signature is {SIGNATURE_LEN}",
                    self.signature.len()
                ),
            });
        }
        Ok(())
    }
}

/// The bytes a signature covers.
fn signed_bytes(kind: &str, key_expr: &str, envelope: (&UavId, u64, CommonTime, &[u8])) -> Vec<u8> {
    let (sender, counter, time, payload) = envelope;
    // Serialising strings, integers and byte slices into a Vec cannot fail.
    postcard::to_stdvec(&(DOMAIN, kind, key_expr, sender, counter, time, payload)).unwrap_or_default()
}

/// The Zenoh encoding of a signed sample in `format`, e.g. `application/postcard;ultraspot.signed`.
pub fn signed_encoding(format: WireFormat) -> String {
    format!("{};{SIGNED_SCHEMA}", format.encoding())
}

/// Whether a sample's Zenoh encoding says it carries a [`Signed`] envelope.
pub fn is_signed(encoding: &str) -> bool {
    encoding.split(';').nth(1).is_some_and(|schema| schema.trim() == SIGNED_SCHEMA)
}

/// An ed25519 public key, written as 64 hex digits in rosters.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct PublicKey(pub [u8; PUBLIC_KEY_LEN]);

impl fmt::Display for PublicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
    }
}

impl fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PublicKey({self})")
    }
}

impl std::str::FromStr for PublicKey {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s.len() != 2 * PUBLIC_KEY_LEN || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(format!("an ed25519 public key is {} hex digits", 2 * PUBLIC_KEY_LEN));
        }
        let mut key = [0u8; PUBLIC_KEY_LEN];
        for (i, byte) in key.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
        }
        Ok(PublicKey(key))
    }
}

/// Why a private key was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not an ed25519 private key (PKCS#8): {0}")]
pub struct KeyRejected(String);

/// One UAV's ed25519 private key.
pub struct SigningKey(Ed25519KeyPair);

impl SigningKey {
    /// From a PKCS#8 document (v1 or v2, DER), as `ultraspot keys` writes them.
    pub fn from_pkcs8(der: &[u8]) -> Result<Self, KeyRejected> {
        Ed25519KeyPair::from_pkcs8_maybe_unchecked(der).map(Self).map_err(|e| KeyRejected(e.to_string()))
    }

    /// From the 32-byte seed itself (tests, fixed vectors).
    pub fn from_seed(seed: &[u8; 32]) -> Self {
        // Any 32 bytes are a valid seed; only the length is checked.
        Self(Ed25519KeyPair::from_seed_unchecked(seed).unwrap_or_else(|_| unreachable!("a 32-byte seed")))
    }

    pub fn public_key(&self) -> PublicKey {
        let mut key = [0u8; PUBLIC_KEY_LEN];
        key.copy_from_slice(self.0.public_key().as_ref());
        PublicKey(key)
    }
}

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SigningKey(public {})", self.public_key())
    }
}

/// Signs everything one UAV sends.
#[derive(Debug)]
pub struct Signer {
    key: SigningKey,
    sender: UavId,
    next_counter: u64,
}

impl Signer {
    /// `first_counter` should be the sender's clock at start-up (ns since the epoch): counters
    /// then keep increasing across restarts as long as fewer than one message per nanosecond
    /// was sent, and receivers that remember the old counters accept the new ones.
    pub fn new(key: SigningKey, sender: UavId, first_counter: u64) -> Self {
        Self { key, sender, next_counter: first_counter }
    }

    pub fn sender(&self) -> &UavId {
        &self.sender
    }

    /// Signs `payload`, an encoded message of `kind` to be put under `key_expr`, at `now`.
    pub fn sign(&mut self, kind: &str, key_expr: &str, payload: Vec<u8>, now: CommonTime) -> Signed {
        let counter = self.next_counter;
        self.next_counter = self.next_counter.saturating_add(1);
        let signature =
            self.key.0.sign(&signed_bytes(kind, key_expr, (&self.sender, counter, now, &payload)));
        Signed {
            sender: self.sender.clone(),
            counter,
            time: now,
            payload,
            signature: signature.as_ref().to_vec(),
        }
    }

    /// Encodes `msg` in `format` and wraps it in a signed envelope, encoded the same way; put
    /// it under `key_expr` (only there does it verify) with the Zenoh encoding
    /// [`signed_encoding`]`(format)`.
    pub fn seal<M: Message>(
        &mut self,
        msg: &M,
        key_expr: &str,
        format: WireFormat,
        now: CommonTime,
    ) -> Result<Vec<u8>, EncodeError> {
        let payload = codec::encode(msg, format)?;
        codec::encode(&self.sign(M::KIND, key_expr, payload, now), format)
    }
}

/// The public keys of the UAVs whose messages are accepted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Roster(pub BTreeMap<UavId, PublicKey>);

impl Roster {
    pub fn key(&self, uav: &UavId) -> Option<&PublicKey> {
        self.0.get(uav)
    }
}

/// Why a payload was refused (counted per reason, never acted on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rejection {
    /// No signed envelope where one is required.
    Unsigned,
    /// Signed by someone other than the UAV the message speaks for (a spot's owner, a pose's
    /// UAV, a request's visitor, the owner that was asked).
    NotTheAuthor,
    /// The sender has no key in the roster.
    UnknownSender,
    /// The signature does not match the sender's key over these bytes and this key expression
    /// (also: a genuine payload put under another key than it was signed for).
    BadSignature,
    /// The counter was seen already, or is older than the replay window.
    Replayed,
    /// Signed further from the receiver's `now` than the allowed skew.
    Stale,
    /// Signed before the receiver started: it cannot tell whether the counter was used already
    /// (a message captured before a restart and replayed after it).
    BeforeStart,
}

impl Rejection {
    pub const ALL: [Rejection; 7] = [
        Rejection::Unsigned,
        Rejection::NotTheAuthor,
        Rejection::UnknownSender,
        Rejection::BadSignature,
        Rejection::Replayed,
        Rejection::Stale,
        Rejection::BeforeStart,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::Unsigned => "unsigned",
            Rejection::NotTheAuthor => "not the author",
            Rejection::UnknownSender => "unknown key",
            Rejection::BadSignature => "bad signature",
            Rejection::Replayed => "replayed",
            Rejection::Stale => "stale",
            Rejection::BeforeStart => "signed before this receiver started",
        }
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A refused payload.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// `sender` is who the envelope claims (or the message's author when unsigned); `first`
    /// is set the first time this sender is refused for this reason, to log it once.
    #[error("{kind} from {sender}: {reason}")]
    Rejected { kind: &'static str, sender: String, reason: Rejection, first: bool },
}

/// How many payloads a [`Verifier`] accepted and refused.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct VerifyCounts {
    pub accepted: u64,
    pub rejected: BTreeMap<Rejection, u64>,
}

impl VerifyCounts {
    pub fn rejected(&self, reason: Rejection) -> u64 {
        self.rejected.get(&reason).copied().unwrap_or(0)
    }

    pub fn total_rejected(&self) -> u64 {
        self.rejected.values().sum()
    }
}

impl fmt::Display for VerifyCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} verified; rejected:", self.accepted)?;
        for (i, reason) in Rejection::ALL.into_iter().enumerate() {
            write!(f, "{} {} {reason}", if i == 0 { "" } else { "," }, self.rejected(reason))?;
        }
        Ok(())
    }
}

/// The newest counter seen and which of the [`REPLAY_WINDOW`] before it were seen (bit i:
/// `newest - i`).
#[derive(Debug, Clone, Copy)]
struct ReplayWindow {
    newest: u64,
    seen: u64,
}

impl ReplayWindow {
    fn new(counter: u64) -> Self {
        Self { newest: counter, seen: 1 }
    }

    /// Records `counter`; false if it was seen already or is too old to tell.
    fn accept(&mut self, counter: u64) -> bool {
        if counter > self.newest {
            let shift = counter - self.newest;
            self.seen = if shift >= REPLAY_WINDOW { 1 } else { (self.seen << shift) | 1 };
            self.newest = counter;
            return true;
        }
        let back = self.newest - counter;
        if back >= REPLAY_WINDOW || self.seen & (1 << back) != 0 {
            return false;
        }
        self.seen |= 1 << back;
        true
    }
}

/// Checks signed payloads against the roster; the receiving side of [`Signer`].
#[derive(Debug)]
pub struct Verifier {
    roster: Roster,
    max_skew_ns: i64,
    /// Envelopes signed before this instant are refused ([`Rejection::BeforeStart`]).
    started: Option<CommonTime>,
    windows: HashMap<(UavId, &'static str), ReplayWindow>,
    reported: HashSet<(String, Rejection)>,
    counts: VerifyCounts,
}

impl Verifier {
    /// Accepts messages of the UAVs in `roster` signed within `max_skew_ns` of the receiver's
    /// clock (either side: a sender's clock may run ahead).
    pub fn new(roster: Roster, max_skew_ns: i64) -> Self {
        Self {
            roster,
            max_skew_ns,
            started: None,
            windows: HashMap::new(),
            reported: HashSet::new(),
            counts: VerifyCounts::default(),
        }
    }

    /// Refuses envelopes signed before `started`, the receiver's start-up: its replay windows
    /// are empty then, so a message captured before a restart would pass them. Peers' messages
    /// in flight at the restart are lost once (the skew's worth), as they would be anyway.
    #[must_use]
    pub fn refusing_before(mut self, started: CommonTime) -> Self {
        self.started = Some(started);
        self
    }

    /// Accepts the senders of `roster` from now on (a revocation, a member added); the replay
    /// windows and counts carry on.
    pub fn set_roster(&mut self, roster: Roster) {
        self.roster = roster;
    }

    pub fn counts(&self) -> &VerifyCounts {
        &self.counts
    }

    /// Decodes a payload that must be signed, received under `key_expr`: the envelope in the
    /// format of `encoding`, the message inside it, then checks that its signer is
    /// `author(&message)`, is in the roster, signed it within the skew for this key, with a
    /// valid signature, and never sent this counter for this kind before. Only then is the
    /// counter recorded.
    pub fn open<M: Message>(
        &mut self,
        bytes: &[u8],
        encoding: &str,
        key_expr: &str,
        now: CommonTime,
        author: impl FnOnce(&M) -> UavId,
    ) -> Result<M, Refused> {
        if !is_signed(encoding) {
            let msg: M = codec::decode_with_encoding(bytes, encoding)?;
            let sender = author(&msg).to_string();
            return Err(self.reject(M::KIND, sender, Rejection::Unsigned));
        }
        let format = WireFormat::from_encoding(encoding).unwrap_or_default();
        let envelope: Signed = codec::decode(bytes, format)?;
        let msg: M = codec::decode(&envelope.payload, format)?;
        if author(&msg) != envelope.sender {
            return Err(self.reject(M::KIND, envelope.sender.to_string(), Rejection::NotTheAuthor));
        }
        self.verify(M::KIND, key_expr, &envelope, now)
            .map_err(|reason| self.reject(M::KIND, envelope.sender.to_string(), reason))?;
        self.counts.accepted += 1;
        Ok(msg)
    }

    /// The checks of [`Verifier::open`] on an envelope of `kind`; records the counter when
    /// everything else passed.
    pub fn verify(
        &mut self,
        kind: &'static str,
        key_expr: &str,
        envelope: &Signed,
        now: CommonTime,
    ) -> Result<(), Rejection> {
        let key = self.roster.key(&envelope.sender).ok_or(Rejection::UnknownSender)?;
        if now.nanos_since(envelope.time).checked_abs().is_none_or(|skew| skew > self.max_skew_ns) {
            return Err(Rejection::Stale);
        }
        if self.started.is_some_and(|started| envelope.time < started) {
            return Err(Rejection::BeforeStart);
        }
        let signed = signed_bytes(
            kind,
            key_expr,
            (&envelope.sender, envelope.counter, envelope.time, &envelope.payload),
        );
        UnparsedPublicKey::new(&ED25519, key.0)
            .verify(&signed, &envelope.signature)
            .map_err(|_| Rejection::BadSignature)?;
        match self.windows.get_mut(&(envelope.sender.clone(), kind)) {
            Some(window) => window.accept(envelope.counter).then_some(()).ok_or(Rejection::Replayed),
            None => {
                self.windows.insert((envelope.sender.clone(), kind), ReplayWindow::new(envelope.counter));
                Ok(())
            }
        }
    }

    fn reject(&mut self, kind: &'static str, sender: String, reason: Rejection) -> Refused {
        *self.counts.rejected.entry(reason).or_default() += 1;
        let key = (sender, reason);
        let first = !self.reported.contains(&key) && self.reported.len() < MAX_REPORTED_SENDERS;
        if first {
            self.reported.insert(key.clone());
        }
        Refused::Rejected { kind, sender: key.0, reason, first }
    }
}

/// Decodes a payload whether or not it is signed, without checking the signature: for
/// displays and tools that show what the swarm says (the viewer bridge, test observers). An
/// agent that acts on messages uses a [`Verifier`].
pub fn decode_unverified<M: Message>(bytes: &[u8], encoding: &str) -> Result<M, DecodeError> {
    if !is_signed(encoding) {
        return codec::decode_with_encoding(bytes, encoding);
    }
    let format = WireFormat::from_encoding(encoding).unwrap_or_default();
    let envelope: Signed = codec::decode(bytes, format)?;
    codec::decode(&envelope.payload, format)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::NANOS_PER_SEC;

    fn uav(id: &str) -> UavId {
        UavId::new(id).unwrap()
    }

    #[test]
    fn the_replay_window_accepts_each_counter_once_and_tolerates_reordering() {
        let mut w = ReplayWindow::new(100);
        assert!(!w.accept(100), "the first counter again");
        assert!(w.accept(103));
        assert!(w.accept(101), "late but inside the window");
        assert!(!w.accept(101), "late and seen");
        assert!(w.accept(102));
        assert!(w.accept(103 + REPLAY_WINDOW - 1));
        assert!(!w.accept(103), "now exactly one window behind the newest");
        assert!(w.accept(104), "unseen, still inside");
        assert!(w.accept(u64::MAX));
        assert!(!w.accept(u64::MAX));
        assert!(!w.accept(0));
    }

    #[test]
    fn public_keys_are_64_hex_digits() {
        let key = SigningKey::from_seed(&[1; 32]).public_key();
        assert_eq!(key.to_string().parse::<PublicKey>(), Ok(key));
        assert!("abc".parse::<PublicKey>().is_err());
        assert!("zz".repeat(32).parse::<PublicKey>().is_err());
    }

    #[test]
    fn skew_is_checked_both_ways() {
        let key = SigningKey::from_seed(&[2; 32]);
        let roster = Roster([(uav("a"), key.public_key())].into());
        let mut signer = Signer::new(key, uav("a"), 1);
        let mut verifier = Verifier::new(roster, NANOS_PER_SEC);
        let now = CommonTime(100 * NANOS_PER_SEC);
        for (signed_at, ok) in [
            (now - NANOS_PER_SEC, true),
            (now + NANOS_PER_SEC, true),
            (now - NANOS_PER_SEC - 1, false),
            (now + NANOS_PER_SEC + 1, false),
        ] {
            let envelope = signer.sign("pose", "swarm/a/pose", vec![1], signed_at);
            assert_eq!(
                verifier.verify("pose", "swarm/a/pose", &envelope, now).is_ok(),
                ok,
                "signed at {signed_at}"
            );
        }
    }
}
