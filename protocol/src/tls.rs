//! The TLS settings every ultraspot process hands to Zenoh, as Zenoh configuration keys.
//!
//! One swarm CA signs a certificate per UAV and per operator (`ultraspot keys`); with mutual
//! TLS each side of a link proves it holds one. The certificate's common name is the member's
//! id, which is what a router's access control matches (`cert_common_names`). This module only
//! builds the keys; reading the files is Zenoh's, checking they exist is the caller's.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// `[tls]`: PEM files; keys in PKCS#8.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The swarm CA's certificate: peers must present a certificate it signed.
    pub ca: PathBuf,
    /// This member's certificate (common name = its id).
    pub certificate: PathBuf,
    /// This member's private key.
    pub private_key: PathBuf,
    /// Require a certificate from the other side of every link too (default: true).
    #[serde(default = "mtls_default")]
    pub mtls: bool,
}

fn mtls_default() -> bool {
    true
}

impl TlsFiles {
    /// Each file with the name of its setting, for error messages.
    pub fn files(&self) -> [(&'static str, &Path); 3] {
        [("ca", &self.ca), ("certificate", &self.certificate), ("private_key", &self.private_key)]
    }

    /// `(key, JSON5 value)` pairs for `zenoh::Config::insert_json5`: the same certificate on
    /// the links this node opens and on those it accepts.
    pub fn zenoh_settings(&self) -> Vec<(&'static str, String)> {
        let path = |p: &Path| json_string(&p.to_string_lossy());
        vec![
            ("transport/link/tls/root_ca_certificate", path(&self.ca)),
            ("transport/link/tls/listen_certificate", path(&self.certificate)),
            ("transport/link/tls/listen_private_key", path(&self.private_key)),
            ("transport/link/tls/connect_certificate", path(&self.certificate)),
            ("transport/link/tls/connect_private_key", path(&self.private_key)),
            ("transport/link/tls/enable_mtls", self.mtls.to_string()),
        ]
    }
}

/// Whether a Zenoh endpoint is encrypted by these settings (`tls/HOST:PORT`).
pub fn is_tls_endpoint(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
}

/// A JSON string literal (JSON is JSON5).
fn json_string(s: &str) -> String {
    serde_json::Value::from(s).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_name_each_file_once_per_direction_and_quote_paths() {
        let tls = TlsFiles {
            ca: "/k/ca.pem".into(),
            certificate: "/k/a \"x\".pem".into(),
            private_key: "/k/a.key".into(),
            mtls: true,
        };
        let settings = tls.zenoh_settings();
        assert!(settings.contains(&("transport/link/tls/connect_certificate", r#""/k/a \"x\".pem""#.into())));
        assert!(settings.contains(&("transport/link/tls/enable_mtls", "true".into())));
        assert_eq!(settings.len(), 6);
        assert!(is_tls_endpoint("tls/127.0.0.1:7447") && !is_tls_endpoint("tcp/127.0.0.1:7447"));
    }
}
