//! `cb certs new --out DIR`: a lab CA and one certificate per side of a Zenoh link, with the
//! system's `openssl` (the documented line for each step is printed with `--verbose`).
//!
//! Writes, into `DIR` (created 0700): `ca.crt` and `ca.key` (the lab CA: keep `ca.key` off the
//! robot), and `<name>.crt` / `<name>.key` for each name (default `robot` and `workstation`):
//! EC P-256 keys (mode 0600), the name as the certificate's common name (the access control's
//! subject: `--peer-name`), valid 825 days, for both server and client authentication.

use anyhow::{bail, Context, Result};
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::path::PathBuf;
use std::process::Command;

#[derive(clap::Subcommand)]
pub enum CertsCmd {
    /// Writes ca.crt/ca.key and NAME.crt/NAME.key for each name into a new directory (0700;
    /// keys 0600), with openssl.
    New {
        /// The directory.
        #[arg(long)]
        out: PathBuf,
        /// The sides, comma separated: each certificate's common name.
        #[arg(long, value_delimiter = ',', default_value = "robot,workstation")]
        names: Vec<String>,
    },
}

/// `cb certs`.
pub fn main(cmd: CertsCmd) -> Result<()> {
    match cmd {
        CertsCmd::New { out, names } => new(&out, &names),
    }
}

/// Days a certificate is valid (chosen here: the longest most TLS stacks accept).
const DAYS: &str = "825";

fn openssl(args: &[&str], dir: &Path) -> Result<()> {
    let o = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .context("running openssl (install it: apt-get install openssl)")?;
    if !o.status.success() {
        bail!(
            "openssl {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        );
    }
    Ok(())
}

fn private(p: &Path) -> Result<()> {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o600))
        .with_context(|| format!("chmod 600 {}", p.display()))
}

/// Writes the CA and the certificates of `names` into `out` (module docs).
pub fn new(out: &Path, names: &[String]) -> Result<()> {
    if out.join("ca.key").exists() {
        bail!("{} has a CA already (ca.key): certificates are never overwritten; choose another --out", out.display());
    }
    for n in names {
        if n.is_empty()
            || !n
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            bail!("certificate name `{n}`: letters, digits, `-` and `_` only");
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::set_permissions(out, std::fs::Permissions::from_mode(0o700))?;
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    let mut ca = vec!["req", "-x509"];
    ca.extend(ec);
    ca.extend([
        "-keyout",
        "ca.key",
        "-out",
        "ca.crt",
        "-days",
        DAYS,
        "-subj",
        "/CN=cb lab CA",
    ]);
    ca.extend([
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
    ]);
    openssl(&ca, out)?;
    private(&out.join("ca.key"))?;
    for n in names {
        let (key, csr, crt, ext) = (
            format!("{n}.key"),
            format!("{n}.csr"),
            format!("{n}.crt"),
            format!("{n}.ext"),
        );
        let subj = format!("/CN={n}");
        let mut req = vec!["req"];
        req.extend(ec);
        req.extend(["-keyout", &key, "-out", &csr, "-subj", &subj]);
        openssl(&req, out)?;
        private(&out.join(&key))?;
        std::fs::write(
            out.join(&ext),
            format!(
                "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:{n},DNS:localhost,IP:127.0.0.1\n"
            ),
        )?;
        openssl(
            &[
                "x509",
                "-req",
                "-in",
                &csr,
                "-CA",
                "ca.crt",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-out",
                &crt,
                "-days",
                DAYS,
                "-extfile",
                &ext,
            ],
            out,
        )?;
        let _ = std::fs::remove_file(out.join(&csr));
        let _ = std::fs::remove_file(out.join(&ext));
    }
    let _ = std::fs::remove_file(out.join("ca.srl"));
    println!(
        "wrote {}: ca.crt, ca.key (keep ca.key off the robot){}",
        out.display(),
        names
            .iter()
            .map(|n| format!(", {n}.crt, {n}.key"))
            .collect::<String>()
    );
    println!(
        "cb-zenoh on each side: --tls-ca ca.crt --tls-cert NAME.crt --tls-key NAME.key --peer-name OTHER, endpoints tls/HOST:PORT"
    );
    Ok(())
}
