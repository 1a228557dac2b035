//! Security of the swarm link (SPEC §4–5 under attack): who may say what, and proof of it.
//!
//! Three layers, each a configuration choice:
//! - **Transport**: mutual TLS on every Zenoh link (`[tls]`, [`ultraspot_protocol::tls`]),
//!   with certificates from one swarm CA whose common name is the member's id.
//! - **Access control**: a router enforces [`acl::access_control`], built from the roster:
//!   each UAV publishes only under `<prefix>/<own id>/**` and serves only its own schedule
//!   queryable; operators only read.
//! - **End-to-end signatures** (`[signing]`): every payload the agent sends is a
//!   [`ultraspot_protocol::signed::Signed`] envelope; every payload it acts on must verify
//!   against the roster ([`Auth`]). These survive routers, which TLS alone does not.
//!
//! [`keys::generate`] (`ultraspot keys`) makes the CA, certificates, signing keys, the roster
//! and a router configuration for tests and small deployments.

pub mod acl;
pub mod keys;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use serde::{Deserialize, Serialize};
use ultraspot_protocol::codec::EncodeError;
use ultraspot_protocol::signed::{PublicKey, Refused, Roster, Signer, SigningKey, Verifier, VerifyCounts};
use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{Message, UavId, WireFormat};

use crate::clock::Clock;

/// `[signing]`: sign every payload, act only on verified ones.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningSettings {
    /// This UAV's ed25519 private key, PKCS#8 PEM (`<id>/signing.pem` of `ultraspot keys`).
    pub key: PathBuf,
    /// The swarm roster (`roster.toml` of `ultraspot keys`): whose messages are accepted.
    pub roster: PathBuf,
    /// How far a message's signing time may be from this agent's clock, either way, ms of
    /// common time. Older messages are refused even when their counter is new to a receiver
    /// that restarted and forgot the counters.
    #[serde(default = "default_max_skew_ms")]
    pub max_skew_ms: u64,
}

/// Largest `max_skew_ms` accepted: a minute of common time. A wider window lets a captured
/// message be replayed to a receiver that forgot its counters for that long.
pub const MAX_SKEW_MS: u64 = 60_000;

fn default_max_skew_ms() -> u64 {
    // Covers queueing and retries on a loaded link, also on a 10× simulated clock, while a
    // captured message is useless a few seconds later.
    5_000
}

/// Why keys, certificates or the roster could not be used or made.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    // The OS error is in the message and not a `source`: a report that prints the chain would
    // say it twice.
    #[error("cannot read {path}: {error}")]
    Read { path: PathBuf, error: std::io::Error },
    #[error("cannot write {path}: {error}")]
    Write { path: PathBuf, error: std::io::Error },
    #[error("{path}: {problem}")]
    Invalid { path: PathBuf, problem: String },
    #[error("generating {what}: {source}")]
    Generate { what: String, source: rcgen::Error },
}

/// One member of the swarm in the roster.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Member {
    pub id: UavId,
    /// ed25519 public key, 64 hex digits.
    pub public_key: String,
}

/// `roster.toml`: the UAVs and operators of the swarm with their signing keys. UAV ids are
/// also their certificates' common names; the access control is generated from it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RosterFile {
    #[serde(rename = "uav", default)]
    pub uavs: Vec<Member>,
    #[serde(rename = "operator", default)]
    pub operators: Vec<Member>,
    /// Members whose keys are no longer accepted (a lost or compromised UAV). An agent reads
    /// the roster again on SIGHUP: a revocation takes effect without a restart.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub revoked: Vec<UavId>,
}

impl RosterFile {
    /// Reads and checks a roster: valid keys, every id once.
    pub fn load(path: &Path) -> Result<RosterFile, SecurityError> {
        let text = read(path)?;
        let invalid = |problem: String| SecurityError::Invalid { path: path.to_owned(), problem };
        let roster: RosterFile = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        let mut ids = BTreeSet::new();
        for member in roster.uavs.iter().chain(&roster.operators) {
            member
                .public_key
                .parse::<PublicKey>()
                .map_err(|e| invalid(format!("{}: public_key: {e}", member.id)))?;
            if !ids.insert(&member.id) {
                return Err(invalid(format!("{} appears twice", member.id)));
            }
        }
        Ok(roster)
    }

    /// The keys of the UAVs not revoked: the senders whose messages agents act on. Operators
    /// only read.
    pub fn signers(&self) -> Roster {
        Roster(
            self.uavs
                .iter()
                .filter(|m| !self.revoked.contains(&m.id))
                .filter_map(|m| Some((m.id.clone(), m.public_key.parse::<PublicKey>().ok()?)))
                .collect(),
        )
    }
}

fn read(path: &Path) -> Result<String, SecurityError> {
    std::fs::read_to_string(path).map_err(|error| SecurityError::Read { path: path.to_owned(), error })
}

/// Reads an ed25519 private key from a PKCS#8 PEM file.
pub fn load_signing_key(path: &Path) -> Result<SigningKey, SecurityError> {
    let invalid = |problem: String| SecurityError::Invalid { path: path.to_owned(), problem };
    let pem = pem::parse(read(path)?).map_err(|e| invalid(e.to_string()))?;
    if pem.tag() != "PRIVATE KEY" {
        return Err(invalid(format!("holds a {:?}, not a PRIVATE KEY", pem.tag())));
    }
    SigningKey::from_pkcs8(pem.contents()).map_err(|e| invalid(e.to_string()))
}

/// The signer and verifier of one agent's link, shared by its tasks.
pub struct Auth {
    signer: Mutex<Signer>,
    verifier: Mutex<Verifier>,
    clock: Arc<dyn Clock>,
    /// Where the roster came from, for [`Auth::reload_roster`].
    roster_path: Option<PathBuf>,
}

impl Auth {
    pub fn new(signer: Signer, verifier: Verifier, clock: Arc<dyn Clock>) -> Auth {
        Auth { signer: Mutex::new(signer), verifier: Mutex::new(verifier), clock, roster_path: None }
    }

    /// Reads the roster file again and accepts its senders from now on; on an error the roster
    /// held stays. Returns the roster read.
    pub fn reload_roster(&self) -> Result<RosterFile, SecurityError> {
        let Some(path) = &self.roster_path else {
            return Err(SecurityError::Invalid {
                path: PathBuf::new(),
                problem: "no roster file to read".into(),
            });
        };
        let roster = RosterFile::load(path)?;
        self.verifier.lock().unwrap_or_else(PoisonError::into_inner).set_roster(roster.signers());
        Ok(roster)
    }

    /// The signer of `uav` and a verifier of `roster`, read from `settings.roster` (and read
    /// again from there on [`Auth::reload_roster`]). Refuses a key that is not the roster's key
    /// of `uav`, which would make every peer reject this agent.
    pub fn load(
        settings: &SigningSettings,
        roster: &RosterFile,
        uav: &UavId,
        clock: Arc<dyn Clock>,
    ) -> Result<Auth, SecurityError> {
        let key = load_signing_key(&settings.key)?;
        let roster = roster.signers();
        if roster.key(uav) != Some(&key.public_key()) {
            return Err(SecurityError::Invalid {
                path: settings.key.clone(),
                problem: format!("is not the key of UAV {uav} in {}", settings.roster.display()),
            });
        }
        // Counters start at the clock so that they keep increasing across restarts.
        let first_counter = u64::try_from(clock.now().as_nanos()).unwrap_or(0);
        let max_skew_ns =
            i64::try_from(settings.max_skew_ms).unwrap_or(i64::MAX).saturating_mul(NANOS_PER_MILLI);
        let verifier = Verifier::new(roster, max_skew_ns).refusing_before(clock.now());
        let mut auth = Auth::new(Signer::new(key, uav.clone(), first_counter), verifier, clock);
        auth.roster_path = Some(settings.roster.clone());
        Ok(auth)
    }

    /// `msg` encoded in `format` and signed now, for `key_expr` (the key it is put under).
    pub fn seal<M: Message>(
        &self,
        msg: &M,
        key_expr: &str,
        format: WireFormat,
    ) -> Result<Vec<u8>, EncodeError> {
        let now = self.clock.now();
        self.signer.lock().unwrap_or_else(PoisonError::into_inner).seal(msg, key_expr, format, now)
    }

    /// A payload received under `key_expr`, if it is a verified message of `author(msg)`
    /// signed for that key.
    pub fn open<M: Message>(
        &self,
        bytes: &[u8],
        encoding: &str,
        key_expr: &str,
        author: impl FnOnce(&M) -> UavId,
    ) -> Result<M, Refused> {
        let now = self.clock.now();
        self.verifier
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .open(bytes, encoding, key_expr, now, author)
    }

    pub fn counts(&self) -> VerifyCounts {
        self.verifier.lock().unwrap_or_else(PoisonError::into_inner).counts().clone()
    }
}
