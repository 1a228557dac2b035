//! `ultraspot keys`: a swarm CA, a certificate and a signing key per member, the roster and a
//! router configuration, for tests and small deployments; `--reissue` makes one member's (or
//! the router's) certificate and keys again under the existing CA.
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
//! Certificates by role: only the router's certificate names the router's hosts (`localhost`,
//! `127.0.0.1` and `--router-host`) for server use. A member's certificate is a client's,
//! unless the member accepts links (a peer mesh without a router): then it serves the names
//! and addresses it is reached at (`--listen-host ID=HOST`), none of the router's. A member
//! taken over can then stand in neither for the router nor for another member.
//!
//! Private keys are written readable by their owner only. A directory that already holds a CA
//! is refused rather than overwritten: re-keying a swarm is a deliberate act.

use std::collections::BTreeMap;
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

/// The names on the router's certificate whatever else it serves.
const ROUTER_DEFAULT_HOSTS: [&str; 2] = ["localhost", "127.0.0.1"];

/// What to make.
#[derive(Debug, Clone)]
pub struct KeySet {
    pub out: PathBuf,
    pub uavs: Vec<UavId>,
    pub operators: Vec<UavId>,
    /// DNS names and IP addresses of the router besides `localhost` and `127.0.0.1`: the hosts
    /// members connect to. On the router's certificate only.
    pub router_hosts: Vec<String>,
    /// The members that accept links, and the DNS names or IP addresses they are reached at;
    /// every other member's certificate is for a client only.
    pub listen_hosts: BTreeMap<UavId, Vec<String>>,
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
    let router_hosts = router_names(&set.router_hosts);
    for (i, id) in members.iter().enumerate() {
        let problem = if id.as_str() == ROUTER_ID {
            Some(format!("{ROUTER_ID:?} is the router's certificate"))
        } else if members[..i].contains(id) {
            Some(format!("{id} is named twice"))
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(invalid(&set.out, problem));
        }
    }
    for (id, hosts) in &set.listen_hosts {
        if !members.contains(&id) {
            return Err(invalid(&set.out, format!("--listen-host {id}=…: {id} is not a member of the set")));
        }
        check_member_hosts(&set.out, id, hosts, &router_hosts)?;
    }
    if set.out.join("ca.key").exists() {
        return Err(invalid(&set.out, "holds a swarm CA already (ca.key); choose an empty directory".into()));
    }
    let out = absolute(&set.out)?;
    let mut written = Written::default();

    let ca_key = KeyPair::generate().map_err(generated("the CA key"))?;
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).map_err(generated("the CA"))?;
    ca_params.distinguished_name.push(DnType::CommonName, "ultraspot swarm CA");
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params.key_usages =
        vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    set_validity(&mut ca_params, set.valid_days);
    let ca_cert = ca_params.self_signed(&ca_key).map_err(generated("the CA"))?;
    written.write(out.join("ca.pem"), &ca_cert.pem(), false)?;
    written.write(out.join("ca.key"), &ca_key.serialize_pem(), true)?;
    let ca = Issuer::new(ca_params, ca_key);

    let mut roster = RosterFile::default();
    for id in &members {
        let serves = set.listen_hosts.get(*id).map_or(&[][..], Vec::as_slice);
        issue_certificate(&out, id.as_str(), serves, false, &ca, set.valid_days, &mut written)?;
        let member = Member { id: (*id).clone(), public_key: issue_signing_key(&out, id, &mut written)? };
        if set.uavs.contains(&member.id) { roster.uavs.push(member) } else { roster.operators.push(member) }
    }
    issue_certificate(&out, ROUTER_ID, &router_hosts, true, &ca, set.valid_days, &mut written)?;
    write_roster(&out, &roster, &mut written)?;
    let router = router_config(&out, &roster, set);
    let router_text = serde_json::to_string_pretty(&router).map_err(|e| invalid(&out, e.to_string()))?;
    written.write(out.join("router.json5"), &router_text, false)?;
    Ok(written.0)
}

/// What `ultraspot keys --reissue` makes again.
#[derive(Debug, Clone)]
pub struct Reissue {
    /// A key set `generate` wrote (its CA key included).
    pub dir: PathBuf,
    /// A member of its roster, or [`ROUTER_ID`].
    pub id: String,
    /// For a member, the names and addresses it accepts links at (none: a client); for the
    /// router, its hosts besides `localhost` and `127.0.0.1`.
    pub hosts: Vec<String>,
    pub valid_days: u32,
}

/// Issues `reissue.id` a new TLS key and certificate under the set's CA and, for a member, a
/// new signing key whose public key replaces the old one in `roster.toml` (agents take it on
/// SIGHUP). Returns the files written.
pub fn reissue(reissue: &Reissue) -> Result<Vec<PathBuf>, SecurityError> {
    let dir = absolute(&reissue.dir)?;
    let read = |name: &str| super::read(&dir.join(name));
    let ca_key = KeyPair::from_pem(&read("ca.key")?)
        .map_err(|e| invalid(&dir.join("ca.key"), format!("not the CA's private key: {e}")))?;
    let ca = Issuer::from_ca_cert_pem(&read("ca.pem")?, ca_key)
        .map_err(|e| invalid(&dir.join("ca.pem"), format!("not a CA certificate: {e}")))?;
    let mut written = Written::default();
    if reissue.id == ROUTER_ID {
        let hosts = router_names(&reissue.hosts);
        issue_certificate(&dir, ROUTER_ID, &hosts, true, &ca, reissue.valid_days, &mut written)?;
        return Ok(written.0);
    }
    let roster_path = dir.join("roster.toml");
    let mut roster = RosterFile::load(&roster_path)?;
    let member = roster
        .uavs
        .iter_mut()
        .chain(roster.operators.iter_mut())
        .find(|m| m.id.as_str() == reissue.id)
        .ok_or_else(|| {
            invalid(&roster_path, format!("{} is not a member (add it with a new key set)", reissue.id))
        })?;
    let router_hosts = served_names(&dir.join(ROUTER_ID).join("cert.pem"))?.names;
    check_member_hosts(&dir, &member.id, &reissue.hosts, &router_hosts)?;
    issue_certificate(
        &dir,
        member.id.as_str(),
        &reissue.hosts,
        false,
        &ca,
        reissue.valid_days,
        &mut written,
    )?;
    member.public_key = issue_signing_key(&dir, &member.id, &mut written)?;
    write_roster(&dir, &roster, &mut written)?;
    Ok(written.0)
}

/// What a TLS certificate may serve: its DNS names and IP addresses, and whether it is for
/// server use at all (a member's client certificate is not).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Served {
    pub names: Vec<String>,
    pub server: bool,
}

/// Reads the names and server use of the PEM certificate at `path`.
pub fn served_names(path: &Path) -> Result<Served, SecurityError> {
    use x509_parser::extensions::GeneralName;
    let text = super::read(path)?;
    let bad = |problem: String| invalid(path, problem);
    let pem = pem::parse(text).map_err(|e| bad(format!("not a PEM certificate: {e}")))?;
    let (_, cert) = x509_parser::parse_x509_certificate(pem.contents())
        .map_err(|e| bad(format!("not a certificate: {e}")))?;
    let names = match cert.subject_alternative_name().map_err(|e| bad(e.to_string()))? {
        Some(san) => san
            .value
            .general_names
            .iter()
            .filter_map(|name| match name {
                GeneralName::DNSName(dns) => Some((*dns).to_owned()),
                GeneralName::IPAddress(bytes) => ip_text(bytes),
                _ => None,
            })
            .collect(),
        None => Vec::new(),
    };
    let server =
        cert.extended_key_usage().map_err(|e| bad(e.to_string()))?.is_some_and(|eku| eku.value.server_auth);
    Ok(Served { names, server })
}

fn ip_text(bytes: &[u8]) -> Option<String> {
    match bytes.len() {
        4 => <[u8; 4]>::try_from(bytes).ok().map(|b| std::net::Ipv4Addr::from(b).to_string()),
        16 => <[u8; 16]>::try_from(bytes).ok().map(|b| std::net::Ipv6Addr::from(b).to_string()),
        _ => None,
    }
}

/// The router's names: the defaults and `extra`, each once.
fn router_names(extra: &[String]) -> Vec<String> {
    let mut names: Vec<String> = ROUTER_DEFAULT_HOSTS.iter().map(|h| (*h).to_owned()).collect();
    for host in extra {
        if !names.contains(host) {
            names.push(host.clone());
        }
    }
    names
}

/// A member may not serve a name of the router's: it could stand in for the router.
fn check_member_hosts(
    out: &Path,
    id: &UavId,
    hosts: &[String],
    router_hosts: &[String],
) -> Result<(), SecurityError> {
    match hosts.iter().find(|h| router_hosts.contains(h)) {
        Some(host) => Err(invalid(
            out,
            format!(
                "{id} would serve {host}, a name of the router's: a member holding it could stand in for the                  router (give the member an address of its own, e.g. 127.0.0.2 on loopback)"
            ),
        )),
        None => Ok(()),
    }
}

/// Files written so far.
#[derive(Default)]
struct Written(Vec<PathBuf>);

impl Written {
    fn write(&mut self, path: PathBuf, contents: &str, private: bool) -> Result<(), SecurityError> {
        write_file(&path, contents, private)?;
        self.0.push(path);
        Ok(())
    }
}

fn generated(what: &str) -> impl Fn(rcgen::Error) -> SecurityError {
    let what = what.to_owned();
    move |source| SecurityError::Generate { what: what.clone(), source }
}

/// `<out>/<id>/cert.pem` and `key.pem`: for the router (server and client use), for a member
/// that accepts links at `serves` (both), or for a client (`serves` empty).
fn issue_certificate(
    out: &Path,
    id: &str,
    serves: &[String],
    router: bool,
    ca: &Issuer<'_, KeyPair>,
    valid_days: u32,
    written: &mut Written,
) -> Result<(), SecurityError> {
    let dir = out.join(id);
    std::fs::create_dir_all(&dir).map_err(|error| SecurityError::Write { path: dir.clone(), error })?;
    let what = format!("{id}'s certificate");
    let mut params = CertificateParams::new(serves.to_vec()).map_err(generated(&what))?;
    params.distinguished_name.push(DnType::CommonName, id);
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = if router || !serves.is_empty() {
        vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth]
    } else {
        vec![ExtendedKeyUsagePurpose::ClientAuth]
    };
    set_validity(&mut params, valid_days);
    let key = KeyPair::generate().map_err(generated(&format!("{id}'s key")))?;
    let cert = params.signed_by(&key, ca).map_err(generated(&what))?;
    written.write(dir.join("cert.pem"), &cert.pem(), false)?;
    written.write(dir.join("key.pem"), &key.serialize_pem(), true)
}

/// `<out>/<id>/signing.pem`; returns its public key in hex.
fn issue_signing_key(out: &Path, id: &UavId, written: &mut Written) -> Result<String, SecurityError> {
    let (signing_pem, public_key) = signing_key(id.as_str())?;
    written.write(out.join(id.as_str()).join("signing.pem"), &signing_pem, true)?;
    Ok(public_key)
}

fn write_roster(out: &Path, roster: &RosterFile, written: &mut Written) -> Result<(), SecurityError> {
    let roster_text = toml::to_string(roster).map_err(|e| invalid(out, e.to_string()))?;
    written.write(
        out.join("roster.toml"),
        &format!("# The swarm's members and their ed25519 public keys (written by `ultraspot keys`).\n{roster_text}"),
        false,
    )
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
            router_hosts: vec![],
            listen_hosts: BTreeMap::new(),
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
    fn only_the_routers_certificate_serves_the_routers_names_and_a_member_serves_its_own_only() {
        let out = temp_dir("roles");
        let _ = std::fs::remove_dir_all(&out);
        let mut set = key_set(&out);
        set.router_hosts = vec!["gs.local".into()];
        set.listen_hosts = [("a".parse().unwrap(), vec!["127.0.0.2".into(), "a.local".into()])].into();
        generate(&set).unwrap();
        let served = |id: &str| served_names(&out.join(id).join("cert.pem")).unwrap();
        let names = |list: &[&str]| list.iter().map(|n| (*n).to_owned()).collect::<Vec<_>>();
        assert_eq!(
            served(ROUTER_ID),
            Served { names: names(&["localhost", "127.0.0.1", "gs.local"]), server: true }
        );
        assert_eq!(served("a"), Served { names: names(&["127.0.0.2", "a.local"]), server: true });
        for client in ["b", "op"] {
            assert_eq!(served(client), Served { names: vec![], server: false }, "{client} is a client");
        }
        std::fs::remove_dir_all(&out).unwrap();

        // A member may not serve one of the router's names.
        for routers in ["127.0.0.1", "localhost", "gs.local"] {
            let mut set = key_set(&out);
            set.router_hosts = vec!["gs.local".into()];
            set.listen_hosts = [("b".parse().unwrap(), vec![routers.into()])].into();
            let refused = generate(&set).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(
                refused.contains(&format!("b would serve {routers}, a name of the router's")),
                "{refused}"
            );
            assert!(!out.join("ca.pem").exists(), "nothing written");
        }
    }

    #[test]
    fn a_reissued_member_has_a_new_certificate_and_signing_key_under_the_same_ca() {
        let out = temp_dir("reissue");
        let _ = std::fs::remove_dir_all(&out);
        generate(&key_set(&out)).unwrap();
        let read = |path: &str| std::fs::read_to_string(out.join(path)).unwrap();
        let (ca, old_cert, old_signing) = (read("ca.pem"), read("b/cert.pem"), read("b/signing.pem"));
        let old_roster = RosterFile::load(&out.join("roster.toml")).unwrap();
        let reissue_b =
            |hosts: Vec<String>| reissue(&Reissue { dir: out.clone(), id: "b".into(), hosts, valid_days: 7 });
        let written = reissue_b(vec!["127.0.0.3".into()]).unwrap();
        let files: Vec<String> = written
            .iter()
            .map(|p| p.strip_prefix(out.canonicalize().unwrap()).unwrap().display().to_string())
            .collect();
        assert_eq!(files, ["b/cert.pem", "b/key.pem", "b/signing.pem", "roster.toml"]);
        assert_eq!(read("ca.pem"), ca, "the CA stays");
        assert!(read("b/cert.pem") != old_cert && read("b/signing.pem") != old_signing);
        // The new certificate is the CA's, for b, serving what it was asked to, for 7 days.
        let der = |text: &str| pem::parse(text).unwrap().contents().to_vec();
        let (ca_der, cert_der) = (der(&ca), der(&read("b/cert.pem")));
        let (_, ca_cert) = x509_parser::parse_x509_certificate(&ca_der).unwrap();
        let (_, cert) = x509_parser::parse_x509_certificate(&cert_der).unwrap();
        assert!(cert.verify_signature(Some(ca_cert.public_key())).is_ok(), "signed by the swarm CA");
        assert_eq!(cert.subject().iter_common_name().next().unwrap().as_str().unwrap(), "b");
        let lifetime = cert.validity().not_after.timestamp() - cert.validity().not_before.timestamp();
        assert_eq!(lifetime, 7 * 86_400 + 3600, "7 days from an hour ago");
        assert_eq!(served_names(&out.join("b/cert.pem")).unwrap().names, ["127.0.0.3"]);
        // The roster holds b's new public key, a's old one.
        let roster = RosterFile::load(&out.join("roster.toml")).unwrap();
        let new_key = load_signing_key(&out.join("b/signing.pem")).unwrap().public_key();
        assert_eq!(roster.signers().key(&"b".parse().unwrap()), Some(&new_key));
        assert_eq!(
            roster.signers().key(&"a".parse().unwrap()),
            old_roster.signers().key(&"a".parse().unwrap())
        );
        // Unknown members, and the router's names for a member, are refused.
        let unknown = reissue(&Reissue { dir: out.clone(), id: "zz".into(), hosts: vec![], valid_days: 7 });
        assert!(unknown.err().map(|e| e.to_string()).unwrap_or_default().contains("zz is not a member"));
        let stand_in = reissue_b(vec!["127.0.0.1".into()]).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(stand_in.contains("a name of the router's"), "{stand_in}");
        std::fs::remove_dir_all(&out).unwrap();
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
