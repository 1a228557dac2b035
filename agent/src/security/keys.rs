//! `ultraspot keys`: a swarm CA, a certificate and a signing key per member, the roster and a
//! router configuration, for tests and small deployments.
//!
//! Layout of the output directory:
//!
//! ```text
//! ca.pem, ca.key                   the swarm CA (keep ca.key offline)
//! <id>/cert.pem, <id>/key.pem      TLS certificate (common name = id) and its P-256 key, PKCS#8
//! <id>/signing.pem                 the member's ed25519 signing key, PKCS#8
//! router/cert.pem, router/key.pem  the router's TLS identity
//! roster.toml                      every member's id and ed25519 public key
//! router.json5                     zenoh router configuration: mTLS listener + access control
//! ```
//!
//! Private keys are written readable by their owner only. A directory that already holds a CA
//! is refused rather than overwritten: re-keying a swarm is a deliberate act.

use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use ring::rand::SystemRandom;
use ring::signature::Ed25519KeyPair;
use serde_json::{Value, json};
use ultraspot_protocol::signed::SigningKey;
use ultraspot_protocol::tls::TlsFiles;
use ultraspot_protocol::{Keys, UavId};

use super::{Member, RosterFile, SecurityError, acl};

/// The id of the router's certificate; no member may take it.
pub const ROUTER_ID: &str = "router";

/// What to make.
#[derive(Debug, Clone)]
pub struct KeySet {
    pub out: PathBuf,
    pub uavs: Vec<UavId>,
    pub operators: Vec<UavId>,
    /// Extra names and addresses on every certificate besides the id, `localhost` and
    /// `127.0.0.1`: the hosts members connect to (the router's address).
    pub hosts: Vec<String>,
    /// Certificates are valid from an hour ago (clock skew) for this many days.
    pub valid_days: u32,
    /// The key prefix the access control protects.
    pub keys: Keys,
    /// Where `router.json5` listens, e.g. `tls/127.0.0.1:7447`.
    pub router_listen: Vec<String>,
}

/// Writes the key set; returns the files written.
pub fn generate(set: &KeySet) -> Result<Vec<PathBuf>, SecurityError> {
    let members: Vec<&UavId> = set.uavs.iter().chain(&set.operators).collect();
    for (i, id) in members.iter().enumerate() {
        let problem = if id.as_str() == ROUTER_ID {
            Some(format!("{ROUTER_ID:?} is the router's certificate"))
        } else if members[..i].contains(id) {
            Some(format!("{id} is named twice"))
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(SecurityError::Invalid { path: set.out.clone(), problem });
        }
    }
    if set.out.join("ca.key").exists() {
        return Err(SecurityError::Invalid {
            path: set.out.clone(),
            problem: "holds a swarm CA already (ca.key); choose an empty directory".into(),
        });
    }
    let out = absolute(&set.out)?;
    let mut written = Vec::new();
    let mut write = |path: PathBuf, contents: &str, private: bool| -> Result<(), SecurityError> {
        write_file(&path, contents, private)?;
        written.push(path);
        Ok(())
    };

    let generated = |what: &str| {
        let what = what.to_owned();
        move |source| SecurityError::Generate { what, source }
    };
    let ca_key = KeyPair::generate().map_err(generated("the CA key"))?;
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).map_err(generated("the CA"))?;
    ca_params.distinguished_name.push(DnType::CommonName, "ultraspot swarm CA");
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params.key_usages =
        vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    set_validity(&mut ca_params, set.valid_days);
    let ca_cert = ca_params.self_signed(&ca_key).map_err(generated("the CA"))?;
    write(out.join("ca.pem"), &ca_cert.pem(), false)?;
    write(out.join("ca.key"), &ca_key.serialize_pem(), true)?;
    let ca = Issuer::new(ca_params, ca_key);

    let mut roster = RosterFile::default();
    let ids = members.iter().map(|id| id.as_str()).chain([ROUTER_ID]);
    for id in ids {
        let dir = out.join(id);
        std::fs::create_dir_all(&dir).map_err(|error| SecurityError::Write { path: dir.clone(), error })?;
        let mut names = vec![id.to_owned(), "localhost".to_owned(), "127.0.0.1".to_owned()];
        names.extend(set.hosts.iter().cloned());
        let mut params = CertificateParams::new(names).map_err(generated(&format!("{id}'s certificate")))?;
        params.distinguished_name.push(DnType::CommonName, id);
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        set_validity(&mut params, set.valid_days);
        let key = KeyPair::generate().map_err(generated(&format!("{id}'s key")))?;
        let cert = params.signed_by(&key, &ca).map_err(generated(&format!("{id}'s certificate")))?;
        write(dir.join("cert.pem"), &cert.pem(), false)?;
        write(dir.join("key.pem"), &key.serialize_pem(), true)?;
        if id == ROUTER_ID {
            continue;
        }
        let (signing_pem, public_key) = signing_key(id)?;
        write(dir.join("signing.pem"), &signing_pem, true)?;
        let member = Member { id: id.parse().map_err(|e| invalid(&out, format!("{e}")))?, public_key };
        if set.uavs.contains(&member.id) { roster.uavs.push(member) } else { roster.operators.push(member) }
    }
    let roster_text = toml::to_string(&roster).map_err(|e| invalid(&out, e.to_string()))?;
    write(
        out.join("roster.toml"),
        &format!(
            "# The swarm's members and their ed25519 public keys (written by `ultraspot keys`).\n{roster_text}"
        ),
        false,
    )?;
    let router = router_config(&out, &roster, set);
    let router_text = serde_json::to_string_pretty(&router).map_err(|e| invalid(&out, e.to_string()))?;
    write(out.join("router.json5"), &router_text, false)?;
    Ok(written)
}

/// The TLS files of member `id` in a key set written to `out`.
pub fn tls_files(out: &Path, id: &str) -> TlsFiles {
    TlsFiles {
        ca: out.join("ca.pem"),
        certificate: out.join(id).join("cert.pem"),
        private_key: out.join(id).join("key.pem"),
        mtls: true,
    }
}

/// A zenoh router configuration: mTLS listener with the router's certificate, no multicast
/// scouting, and the roster's access control.
fn router_config(out: &Path, roster: &RosterFile, set: &KeySet) -> Value {
    let mut config = json!({
        "mode": "router",
        "listen": { "endpoints": set.router_listen },
        "scouting": { "multicast": { "enabled": false } },
        "access_control": acl::access_control(roster, &set.keys),
    });
    for (key, value) in tls_files(out, ROUTER_ID).zenoh_settings() {
        let mut node = &mut config;
        let mut parts = key.split('/').peekable();
        while let Some(part) = parts.next() {
            if parts.peek().is_none() {
                node[part] = serde_json::from_str(&value).unwrap_or(Value::String(value.clone()));
            } else {
                node = &mut node[part];
            }
        }
    }
    config
}

/// An ed25519 key as PKCS#8 PEM, and its public key in hex.
fn signing_key(id: &str) -> Result<(String, String), SecurityError> {
    let fail = |problem: String| SecurityError::Invalid { path: PathBuf::from(id), problem };
    let der = Ed25519KeyPair::generate_pkcs8(&SystemRandom::new())
        .map_err(|_| fail("the system's random source failed".into()))?;
    let public_key = SigningKey::from_pkcs8(der.as_ref()).map_err(|e| fail(e.to_string()))?.public_key();
    Ok((pem::encode(&pem::Pem::new("PRIVATE KEY", der.as_ref().to_vec())), public_key.to_string()))
}

fn set_validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(i64::from(days));
}

fn invalid(path: &Path, problem: String) -> SecurityError {
    SecurityError::Invalid { path: path.to_owned(), problem }
}

fn absolute(dir: &Path) -> Result<PathBuf, SecurityError> {
    std::fs::create_dir_all(dir).map_err(|error| SecurityError::Write { path: dir.to_owned(), error })?;
    dir.canonicalize().map_err(|error| SecurityError::Write { path: dir.to_owned(), error })
}

/// Writes `contents` to `path`; a `private` file is its owner's only (mode 0600 on Unix), also
/// when it existed before with a wider mode, and before the secret is in it.
fn write_file(path: &Path, contents: &str, private: bool) -> Result<(), SecurityError> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    if private {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let restrict = |file: &std::fs::File| -> std::io::Result<()> {
        #[cfg(unix)]
        if private {
            use std::os::unix::fs::PermissionsExt;
            // `mode` above applies to a new file only.
            file.set_permissions(std::fs::Permissions::from_mode(0o600))?;
        }
        #[cfg(not(unix))]
        let _ = (file, private);
        Ok(())
    };
    options
        .open(path)
        .and_then(|mut f| {
            restrict(&f)?;
            f.write_all(contents.as_bytes())
        })
        .map_err(|error| SecurityError::Write { path: path.to_owned(), error })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::security::load_signing_key;

    fn key_set(out: &Path) -> KeySet {
        KeySet {
            out: out.to_owned(),
            uavs: vec!["a".parse().unwrap(), "b".parse().unwrap()],
            operators: vec!["op".parse().unwrap()],
            hosts: vec![],
            valid_days: 30,
            keys: Keys::default(),
            router_listen: vec!["tls/127.0.0.1:7447".into()],
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("ultraspot-keys-{name}-{}", std::process::id()))
    }

    #[test]
    fn every_member_gets_a_certificate_and_a_signing_key_listed_in_the_roster() {
        let out = temp_dir("set");
        let _ = std::fs::remove_dir_all(&out);
        generate(&key_set(&out)).unwrap();
        let roster = RosterFile::load(&out.join("roster.toml")).unwrap();
        let ids = |m: &[Member]| m.iter().map(|m| m.id.to_string()).collect::<Vec<_>>();
        assert_eq!(
            (ids(&roster.uavs), ids(&roster.operators)),
            (vec!["a".into(), "b".into()], vec!["op".to_owned()])
        );
        let b = load_signing_key(&out.join("b/signing.pem")).unwrap();
        assert_eq!(roster.signers().key(&"b".parse().unwrap()), Some(&b.public_key()));
        for id in ["a", "b", "op", ROUTER_ID] {
            let pem = pem::parse(std::fs::read(out.join(id).join("cert.pem")).unwrap()).unwrap();
            let (_, cert) = x509_parser::parse_x509_certificate(pem.contents()).unwrap();
            let cn = cert.subject().iter_common_name().next().unwrap().as_str().unwrap().to_owned();
            assert_eq!(cn, id, "the certificate is named after its member");
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = |path: &str| std::fs::metadata(out.join(path)).unwrap().permissions().mode() & 0o777;
            for private in ["ca.key", "a/key.pem", "a/signing.pem", "op/signing.pem", "router/key.pem"] {
                assert_eq!(mode(private), 0o600, "{private}: private keys are the owner's only");
            }
        }
        let router = zenoh::Config::from_file(out.join("router.json5"));
        assert!(router.is_ok(), "zenoh reads router.json5: {:?}", router.err());
        let again = generate(&key_set(&out));
        assert!(matches!(again, Err(SecurityError::Invalid { .. })), "an existing CA is never overwritten");
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn a_private_key_written_over_a_readable_file_is_the_owners_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = temp_dir("rewrite");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("key.pem");
        std::fs::write(&path, "old").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_file(&path, "secret", true).unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!((mode, std::fs::read_to_string(&path).unwrap().as_str()), (0o600, "secret"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn no_member_may_take_the_routers_name() {
        let out = temp_dir("router-name");
        let mut set = key_set(&out);
        set.uavs.push(ROUTER_ID.parse().unwrap());
        assert!(matches!(generate(&set), Err(SecurityError::Invalid { .. })));
        assert!(!out.join("ca.pem").exists());
    }
}
