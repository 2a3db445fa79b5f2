//! Who a bridge talks to: mutual TLS with a lab CA, and access control that denies by default.
//!
//! * **Endpoints.** A `tcp/` endpoint is plain text: it is refused unless its host is loopback.
//!   Off the machine a bridge speaks `tls/`, with [`Tls`] files; both ends present a
//!   certificate of the lab CA (`enable_mtls`), so a client without one, or with one of
//!   another CA, never opens a session.
//! * **Access control** ([`acl_json`]), with TLS: the only subject is the peer whose
//!   certificate's common name is `--peer-name`; to it this end allows, per direction, exactly
//!   the keys of its configured topics (`put` of `<link>/<topic>` egress for what it sends,
//!   ingress for what it receives), the peers' goodbyes (`<link>/bye/*` ingress, this end's
//!   egress), the liveliness tokens `<link>/alive/*`, and subscriber declarations under
//!   `<link>/**` (so routing works). Everything else is denied.
//!
//! Certificates: `cb certs new --out DIR` (a CA and one certificate per side;
//! docs/SECURITY.md).

use crate::topics::Route;
use std::path::PathBuf;

/// Errors of the bridge's security settings.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    /// Plain TCP to or from another machine.
    #[error("endpoint `{0}`: plain TCP off this machine carries the robot's sections and answers unauthenticated; use `tls/…` with --tls-ca, --tls-cert, --tls-key and --peer-name (make them with `cb certs new --out DIR`), or a loopback address")]
    Plaintext(String),
    /// A TLS endpoint without the files.
    #[error("endpoint `{0}` is TLS but --tls-ca, --tls-cert, --tls-key and --peer-name are not all given")]
    MissingTls(String),
    /// An endpoint this bridge does not speak.
    #[error("endpoint `{0}`: a bridge speaks `tcp/HOST:PORT` (loopback only) or `tls/HOST:PORT`")]
    Protocol(String),
    /// A private key file that others could read or change, or a link.
    #[error("--tls-key: {0}")]
    Key(String),
    /// A file that cannot be read.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// The files of mutual TLS and the peer's expected name.
#[derive(Debug, Clone)]
pub struct Tls {
    /// The lab CA's certificate (PEM): peers' certificates must chain to it.
    pub ca: PathBuf,
    /// This end's certificate (PEM), signed by the CA.
    pub cert: PathBuf,
    /// This end's private key (PEM, PKCS#8).
    pub key: PathBuf,
    /// The common name the peer's certificate must carry (`workstation` for the robot's end).
    pub peer_name: String,
}

fn host_of(endpoint: &str) -> &str {
    let addr = endpoint.split_once('/').map_or("", |(_, a)| a);
    let addr = addr.split('#').next().unwrap_or(addr);
    match addr.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(""),
        None => addr.rsplit_once(':').map_or(addr, |(h, _)| h),
    }
}

fn is_loopback(host: &str) -> bool {
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Checks every endpoint against the TLS settings (module docs).
pub fn check_endpoints(endpoints: &[String], tls: Option<&Tls>) -> Result<(), SecurityError> {
    for e in endpoints {
        match e.split_once('/').map(|(p, _)| p) {
            Some("tcp") if is_loopback(host_of(e)) => {}
            Some("tcp") => return Err(SecurityError::Plaintext(e.clone())),
            Some("tls") if tls.is_none() => return Err(SecurityError::MissingTls(e.clone())),
            Some("tls") => {}
            _ => return Err(SecurityError::Protocol(e.clone())),
        }
    }
    if let Some(t) = tls {
        for p in [&t.ca, &t.cert] {
            std::fs::metadata(p).map_err(|source| SecurityError::File {
                path: p.clone(),
                source,
            })?;
        }
        // The private key is held to the link key's rule: this user's, 0600 or 0400, no link.
        cb_wire::key::open_secret(&t.key).map_err(|e| SecurityError::Key(e.to_string()))?;
    }
    Ok(())
}

/// The `transport/link/tls` settings of mutual TLS, as JSON5 values by key.
pub fn tls_json(t: &Tls) -> Vec<(&'static str, String)> {
    let s = |p: &PathBuf| serde_json::to_string(&p.display().to_string()).unwrap_or_default();
    vec![
        ("transport/link/tls/root_ca_certificate", s(&t.ca)),
        ("transport/link/tls/listen_certificate", s(&t.cert)),
        ("transport/link/tls/listen_private_key", s(&t.key)),
        ("transport/link/tls/connect_certificate", s(&t.cert)),
        ("transport/link/tls/connect_private_key", s(&t.key)),
        ("transport/link/tls/enable_mtls", "true".into()),
        // The peer is known by its certificate's common name (the access control's subject),
        // not by the address it is reached at, which changes between labs.
        ("transport/link/tls/verify_name_on_connect", "false".into()),
    ]
}

/// The access-control configuration (module docs): deny by default, allow the peer named
/// `peer` exactly the configured topics, per direction.
pub fn acl_json(
    link: &str,
    side: &str,
    exports: &[Route],
    imports: &[Route],
    peer: &str,
) -> String {
    let keys =
        |rs: &[Route]| -> Vec<String> { rs.iter().map(|r| format!("{link}/{}", r.wire)).collect() };
    let mut egress = keys(exports);
    egress.push(format!("{link}/bye/{side}"));
    let mut ingress = keys(imports);
    ingress.push(format!("{link}/bye/*"));
    let v = serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [
            {"id": "send", "messages": ["put"], "flows": ["egress"], "permission": "allow",
             "key_exprs": egress},
            {"id": "receive", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": ingress},
            {"id": "routes", "messages": ["declare_subscriber"], "flows": ["egress", "ingress"],
             "permission": "allow", "key_exprs": [format!("{link}/**")]},
            {"id": "alive", "messages": ["liveliness_token", "declare_liveliness_subscriber",
             "liveliness_query"], "flows": ["egress", "ingress"], "permission": "allow",
             "key_exprs": [format!("{link}/alive/*")]},
        ],
        "subjects": [{"id": "peer", "cert_common_names": [peer], "link_protocols": ["tls"]}],
        "policies": [{"rules": ["send", "receive", "routes", "alive"], "subjects": ["peer"]}],
    });
    v.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TLS files that exist: a world-readable CA and certificate, and a private key of this
    /// user's with mode 0600 (made once per test process).
    fn tls() -> Tls {
        use std::os::unix::fs::PermissionsExt;
        let key = std::env::temp_dir().join(format!("cb-zenoh-sec-{}.key", std::process::id()));
        if !key.exists() {
            std::fs::write(&key, b"k").unwrap();
            std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        }
        Tls {
            ca: "/etc/hostname".into(),
            cert: "/etc/hostname".into(),
            key,
            peer_name: "workstation".into(),
        }
    }

    #[test]
    fn plain_tcp_is_loopback_only_and_tls_needs_its_files() {
        let ok = |v: &[&str], t: Option<&Tls>| {
            check_endpoints(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>(), t)
        };
        assert!(ok(
            &["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:1"],
            None
        )
        .is_ok());
        let e = ok(&["tcp/0.0.0.0:7447"], None).unwrap_err().to_string();
        assert!(e.contains("tls/") && e.contains("cb certs new"), "{e}");
        assert!(matches!(
            ok(&["tcp/10.0.0.2:7447"], Some(&tls())),
            Err(SecurityError::Plaintext(_))
        ));
        assert!(matches!(
            ok(&["tls/10.0.0.2:7447"], None),
            Err(SecurityError::MissingTls(_))
        ));
        assert!(ok(&["tls/10.0.0.2:7447"], Some(&tls())).is_ok());
        assert!(matches!(
            ok(&["udp/10.0.0.2:7447"], None),
            Err(SecurityError::Protocol(_))
        ));
        let mut missing = tls();
        missing.cert = "/nonexistent/cert.pem".into();
        assert!(matches!(
            ok(&["tls/10.0.0.2:7447"], Some(&missing)),
            Err(SecurityError::File { .. })
        ));
        // A private key others can read, or a link to one, is refused by the link key's rule.
        let mut open = tls();
        open.key = "/etc/hostname".into();
        let e = ok(&["tls/10.0.0.2:7447"], Some(&open))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/etc/hostname") && e.contains("--tls-key"),
            "{e}"
        );
        let link = std::env::temp_dir().join(format!("cb-zenoh-sec-{}.link", std::process::id()));
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(tls().key, &link).unwrap();
        let mut linked = tls();
        linked.key = link.clone();
        let e = ok(&["tls/10.0.0.2:7447"], Some(&linked))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let _ = std::fs::remove_file(&link);
        let _ = std::fs::remove_file(tls().key);
    }
}
