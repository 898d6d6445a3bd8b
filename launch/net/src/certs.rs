//! `bodyguard certs`: a private certificate authority per deployment, and the checks every
//! bridge runs on its certificate files before it opens a link.
//!
//! ```text
//! bodyguard certs init DIR                                  # DIR/ca.pem, DIR/ca.key (0600)
//! bodyguard certs issue DIR --host a --role learner --san 10.0.0.1
//! bodyguard certs issue DIR --host b --role actors          # DIR/b.pem, DIR/b.key (0600)
//! bodyguard certs show DIR                                  # expiry, CA fingerprint, host, role
//! ```
//!
//! A certificate's subject common name is `<role>@<host>` (`learner@a`, `actors@b`): Zenoh's
//! access control matches peers by common name, and a public CA never issues a name with an
//! `@` in it, so no certificate from outside this deployment can take the role. The host also
//! goes into the subject alternative names (a DNS name, or an IP address when it parses as
//! one), which the actor hosts' TLS check against the address they connect to. Extended key
//! usage separates the roles at the TLS layer too: a learner certificate may serve and
//! connect, an actor certificate may only connect (an actor host never listens).

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use x509_parser::prelude::{FromDer, X509Certificate};

/// Days a CA is valid by default.
pub const CA_DAYS: i64 = 3650;
/// Days a host certificate is valid by default.
pub const HOST_DAYS: i64 = 365;

/// What a certificate lets its host do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// The learner host: listens for actor hosts, publishes weights, credit, control, config.
    Learner,
    /// An actor host: connects to the learner host, publishes transitions, episodes, status.
    Actors,
}

impl Role {
    /// The role's name in certificates and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Learner => "learner",
            Role::Actors => "actors",
        }
    }
}

impl std::str::FromStr for Role {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "learner" => Ok(Role::Learner),
            "actors" => Ok(Role::Actors),
            _ => bail!("unknown role `{s}`: expected learner or actors"),
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The subject common name of `host`'s certificate for `role`.
pub fn common_name(role: Role, host: &str) -> String {
    format!("{role}@{host}")
}

/// The role and host of a common name made by [`common_name`]; `None` for anything else.
pub fn parse_common_name(cn: &str) -> Option<(Role, &str)> {
    let (role, host) = cn.split_once('@')?;
    let role = role.parse().ok()?;
    check_host(host).ok()?;
    Some((role, host))
}

/// Host names: what hosts.toml and `--host` accept (a DNS label sequence or an IP address).
pub fn check_host(host: &str) -> Result<()> {
    if host.is_empty()
        || host.len() > 253
        || !host.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.' || c == ':')
    {
        bail!("host name `{host}` must be 1 to 253 letters, digits, `-`, `.` or `:`");
    }
    Ok(())
}

/// `certs` subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum CertsCommand {
    /// Create a deployment's certificate authority: DIR/ca.pem (copy it to every host) and
    /// DIR/ca.key (owner-only; keep it on the machine that issues certificates).
    Init(InitArgs),
    /// Issue a host's certificate and key, signed by DIR's CA: DIR/HOST.pem and DIR/HOST.key
    /// (owner-only). Copy them, with ca.pem, to that host.
    Issue(IssueArgs),
    /// Show every certificate in DIR (or one file): host, role, expiry, whether DIR's CA
    /// signed it, and the CA's SHA-256 fingerprint.
    Show(ShowArgs),
}

/// `certs init`.
#[derive(clap::Args, Debug)]
pub struct InitArgs {
    /// Directory for the CA (created owner-only if missing).
    pub dir: PathBuf,
    /// The deployment's name, in the CA's common name.
    #[arg(long, default_value = "bodyguard")]
    pub name: String,
    /// Validity in days.
    #[arg(long, default_value_t = CA_DAYS)]
    pub days: i64,
}

/// `certs issue`.
#[derive(clap::Args, Debug)]
pub struct IssueArgs {
    /// The CA's directory (from `certs init`).
    pub dir: PathBuf,
    /// The host's name: the `name` of its `[[remote]]` entry in hosts.toml (actor hosts), or
    /// the name or address actor hosts connect to (the learner host).
    #[arg(long)]
    pub host: String,
    /// learner | actors
    #[arg(long)]
    pub role: Role,
    /// More names or addresses the host is reached by (comma-separated), e.g. the learner
    /// host's IP address when actor hosts connect to `tls/10.0.0.1:7447`.
    #[arg(long, value_delimiter = ',')]
    pub san: Vec<String>,
    /// Validity in days.
    #[arg(long, default_value_t = HOST_DAYS)]
    pub days: i64,
}

/// `certs show`.
#[derive(clap::Args, Debug)]
pub struct ShowArgs {
    /// A CA directory, or one certificate file (then `--ca` names the CA).
    pub path: PathBuf,
    /// The CA certificate to check against (default: ca.pem in the directory).
    #[arg(long)]
    pub ca: Option<PathBuf>,
}

/// Run a `certs` subcommand.
pub fn run(c: CertsCommand) -> Result<()> {
    match c {
        CertsCommand::Init(a) => {
            let fp = init(&a.dir, &a.name, a.days)?;
            println!("CA written to {}: ca.pem (public), ca.key (owner-only)", a.dir.display());
            println!("CA fingerprint (SHA-256): {fp}");
            Ok(())
        }
        CertsCommand::Issue(a) => {
            let (pem, key) = issue(&a.dir, &a.host, a.role, &a.san, a.days)?;
            println!(
                "issued {} for host {} (role {}): {} and {} (owner-only)",
                common_name(a.role, &a.host),
                a.host,
                a.role,
                pem.display(),
                key.display()
            );
            Ok(())
        }
        CertsCommand::Show(a) => {
            print!("{}", show(&a.path, a.ca.as_deref())?);
            Ok(())
        }
    }
}

/// Write `bytes` to a new file that only its owner may read (mode 0600); refuses to
/// overwrite.
pub fn write_private(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(bytes).with_context(|| format!("writing {}", path.display()))?;
    f.sync_all()?;
    Ok(())
}

fn create_private_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    if !dir.exists() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

fn validity(days: i64) -> Result<(time::OffsetDateTime, time::OffsetDateTime)> {
    if !(1..=36500).contains(&days) {
        bail!("--days {days}: give 1 to 36500");
    }
    // A minute of slack for hosts whose clocks run a little behind the issuer's.
    let now = time::OffsetDateTime::now_utc() - time::Duration::minutes(1);
    Ok((now, now + time::Duration::days(days)))
}

/// Create DIR/ca.pem and DIR/ca.key. Returns the CA's SHA-256 fingerprint.
pub fn init(dir: &Path, name: &str, days: i64) -> Result<String> {
    let key_path = dir.join("ca.key");
    if key_path.exists() || dir.join("ca.pem").exists() {
        bail!(
            "{} already holds a CA; a new one would orphan every certificate it issued \
             (remove ca.pem and ca.key first if that is what you want)",
            dir.display()
        );
    }
    create_private_dir(dir)?;
    let key = rcgen::KeyPair::generate().context("generating the CA key")?;
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new())?;
    let mut dn = rcgen::DistinguishedName::new();
    dn.push(rcgen::DnType::CommonName, format!("{name} CA"));
    dn.push(rcgen::DnType::OrganizationName, "bodyguard");
    p.distinguished_name = dn;
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Constrained(0));
    p.key_usages = vec![
        rcgen::KeyUsagePurpose::KeyCertSign,
        rcgen::KeyUsagePurpose::CrlSign,
        rcgen::KeyUsagePurpose::DigitalSignature,
    ];
    (p.not_before, p.not_after) = validity(days)?;
    let cert = p.self_signed(&key).context("signing the CA certificate")?;
    write_private(&key_path, key.serialize_pem().as_bytes())?;
    write_private(&dir.join("ca.pem"), cert.pem().as_bytes())?;
    Ok(fingerprint(cert.der()))
}

/// Issue `host`'s certificate for `role` with DIR's CA. Returns the certificate's and the
/// key's paths.
pub fn issue(
    dir: &Path,
    host: &str,
    role: Role,
    san: &[String],
    days: i64,
) -> Result<(PathBuf, PathBuf)> {
    check_host(host)?;
    for s in san {
        check_host(s).with_context(|| format!("--san {s}"))?;
    }
    let ca_pem = read(&dir.join("ca.pem"))?;
    let ca_key_text = read(&dir.join("ca.key"))?;
    let ca_key = rcgen::KeyPair::from_pem(&ca_key_text)
        .with_context(|| format!("{} is not a private key", dir.join("ca.key").display()))?;
    let issuer = rcgen::Issuer::from_ca_cert_pem(&ca_pem, ca_key)
        .with_context(|| format!("{} is not a CA certificate", dir.join("ca.pem").display()))?;
    let (pem_path, key_path) = (dir.join(format!("{host}.pem")), dir.join(format!("{host}.key")));
    if pem_path.exists() || key_path.exists() {
        bail!(
            "{} or {} exists already; remove both to reissue",
            pem_path.display(),
            key_path.display()
        );
    }
    let mut names = vec![host.to_string()];
    names.extend(san.iter().filter(|s| s.as_str() != host).cloned());
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new())?;
    p.subject_alt_names = names
        .iter()
        .map(|n| match n.parse::<IpAddr>() {
            Ok(ip) => Ok(rcgen::SanType::IpAddress(ip)),
            Err(_) => Ok(rcgen::SanType::DnsName(
                n.as_str().try_into().with_context(|| format!("`{n}` is not a DNS name"))?,
            )),
        })
        .collect::<Result<_>>()?;
    let mut dn = rcgen::DistinguishedName::new();
    dn.push(rcgen::DnType::CommonName, common_name(role, host));
    dn.push(rcgen::DnType::OrganizationName, "bodyguard");
    dn.push(rcgen::DnType::OrganizationalUnitName, role.as_str());
    p.distinguished_name = dn;
    p.is_ca = rcgen::IsCa::ExplicitNoCa;
    p.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = match role {
        Role::Learner => vec![
            rcgen::ExtendedKeyUsagePurpose::ServerAuth,
            rcgen::ExtendedKeyUsagePurpose::ClientAuth,
        ],
        Role::Actors => vec![rcgen::ExtendedKeyUsagePurpose::ClientAuth],
    };
    p.use_authority_key_identifier_extension = true;
    (p.not_before, p.not_after) = validity(days)?;
    let key = rcgen::KeyPair::generate().context("generating the host key")?;
    let cert = p.signed_by(&key, &issuer).context("signing the host certificate")?;
    write_private(&key_path, key.serialize_pem().as_bytes())?;
    write_private(&pem_path, cert.pem().as_bytes())?;
    Ok((pem_path, key_path))
}

fn read(p: &Path) -> Result<String> {
    std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
}

/// Colon-separated SHA-256 of a certificate's DER bytes (as `openssl x509 -fingerprint
/// -sha256` prints it).
pub fn fingerprint(der: &[u8]) -> String {
    let d = ring::digest::digest(&ring::digest::SHA256, der);
    d.as_ref().iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(":")
}

/// The DER bytes of every certificate in a PEM text (at most 16, so a hostile file cannot
/// make us hold an unbounded list).
fn pem_certs(text: &str, what: &Path) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for p in x509_parser::pem::Pem::iter_from_buffer(text.as_bytes()) {
        let p = p.map_err(|e| anyhow::anyhow!("{} is not PEM: {e}", what.display()))?;
        if p.label == "CERTIFICATE" {
            out.push(p.contents);
            if out.len() > 16 {
                bail!("{} holds more than 16 certificates", what.display());
            }
        }
    }
    if out.is_empty() {
        bail!("{} holds no certificate", what.display());
    }
    Ok(out)
}

/// What a host certificate says, after it passed [`check_identity`].
#[derive(Debug, Clone)]
pub struct Identity {
    /// Its role.
    pub role: Role,
    /// Its host.
    pub host: String,
    /// Its subject common name (`<role>@<host>`).
    pub common_name: String,
    /// Expiry, Unix seconds.
    pub not_after: i64,
    /// The CA's fingerprint.
    pub ca_fingerprint: String,
}

/// Certificate files of one host: the deployment's CA, the host's certificate and its key.
#[derive(clap::Args, Debug, Clone, Default, serde::Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The deployment's CA certificate (`certs init`'s ca.pem).
    #[arg(long, value_name = "FILE")]
    pub ca: Option<PathBuf>,
    /// This host's certificate (`certs issue`'s HOST.pem).
    #[arg(long, value_name = "FILE")]
    pub cert: Option<PathBuf>,
    /// This host's private key (`certs issue`'s HOST.key; owner-only).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

impl TlsFiles {
    /// All three, or a clear error naming what is missing.
    pub fn paths(&self) -> Result<(&Path, &Path, &Path)> {
        match (&self.ca, &self.cert, &self.key) {
            (Some(a), Some(c), Some(k)) => Ok((a, c, k)),
            _ => {
                let missing: Vec<&str> =
                    [("--ca", &self.ca), ("--cert", &self.cert), ("--key", &self.key)]
                        .iter()
                        .filter(|(_, v)| v.is_none())
                        .map(|(n, _)| *n)
                        .collect();
                bail!(
                    "mutual TLS needs the CA, this host's certificate and its key; missing {} \
                     (make them with `bodyguard certs`, or give --insecure for plain TCP)",
                    missing.join(", ")
                )
            }
        }
    }

    /// Paths relative to `base` (a hosts file's directory) made absolute.
    pub fn relative_to(&self, base: &Path) -> TlsFiles {
        let f = |p: &Option<PathBuf>| {
            p.as_ref().map(|p| if p.is_absolute() { p.clone() } else { base.join(p) })
        };
        TlsFiles { ca: f(&self.ca), cert: f(&self.cert), key: f(&self.key) }
    }
}

/// Check a host's certificate files before a bridge uses them: the three files exist and
/// parse, the key is owner-only, the certificate is signed by the CA, is valid now, and has
/// `want`'s role. Every failure names the file and the problem.
pub fn check_identity(files: &TlsFiles, want: Role) -> Result<Identity> {
    let (ca, cert, key) = files.paths()?;
    // The CA file may hold several CAs (a bundle, while moving to a new CA).
    let ca_ders = pem_certs(&read(ca)?, ca)?;
    let mut cas = Vec::new();
    for d in &ca_ders {
        let (_, x) = X509Certificate::from_der(d)
            .map_err(|e| anyhow::anyhow!("{}: not an X.509 certificate: {e}", ca.display()))?;
        if !x.is_ca() {
            bail!(
                "{} holds a certificate that is not a CA (use the ca.pem of `certs init`)",
                ca.display()
            );
        }
        cas.push((d, x));
    }
    let cert_text = read(cert)?;
    let cert_der = pem_certs(&cert_text, cert)?.remove(0);
    let (_, x) = X509Certificate::from_der(&cert_der)
        .map_err(|e| anyhow::anyhow!("{}: not an X.509 certificate: {e}", cert.display()))?;
    let Some((ca_der, _)) =
        cas.iter().find(|(_, c)| x.verify_signature(Some(c.public_key())).is_ok())
    else {
        bail!(
            "{} was not issued by the CA in {} (fingerprint {}): issue it with `bodyguard certs \
             issue` from that CA's directory",
            cert.display(),
            ca.display(),
            fingerprint(cas[0].0)
        );
    };
    let ca_der: &[u8] = ca_der;
    let now = time::OffsetDateTime::now_utc().unix_timestamp();
    let (nb, na) = (x.validity().not_before.timestamp(), x.validity().not_after.timestamp());
    if now < nb {
        bail!(
            "{} is not valid yet (from {}); check this host's clock",
            cert.display(),
            x.validity().not_before
        );
    }
    if now > na {
        bail!(
            "{} expired on {}; issue a new one with `bodyguard certs issue`",
            cert.display(),
            x.validity().not_after
        );
    }
    let cn = subject_cn(&x).with_context(|| format!("{} has no common name", cert.display()))?;
    let (role, host) = parse_common_name(&cn).with_context(|| {
        format!(
            "{}: common name `{cn}` is not ROLE@HOST (not made by `bodyguard certs`)",
            cert.display()
        )
    })?;
    if role != want {
        bail!(
            "{} is a certificate for role {role} (`{cn}`); this host needs one for role {want} \
             (`bodyguard certs issue DIR --host NAME --role {want}`)",
            cert.display()
        );
    }
    let key_text = read(key)?;
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(key)?.permissions().mode();
        if mode & 0o077 != 0 {
            bail!(
                "{} is readable by others (mode {:o}); `chmod 600 {0}`",
                key.display(),
                mode & 0o777
            );
        }
    }
    let kp = rcgen::KeyPair::from_pem(&key_text)
        .with_context(|| format!("{} is not a private key in PEM", key.display()))?;
    if rcgen::PublicKeyData::subject_public_key_info(&kp) != x.public_key().raw {
        bail!("{} is not the key of {}", key.display(), cert.display());
    }
    Ok(Identity {
        role,
        host: host.to_string(),
        common_name: cn.clone(),
        not_after: na,
        ca_fingerprint: fingerprint(ca_der),
    })
}

fn general_name(g: &x509_parser::extensions::GeneralName<'_>) -> String {
    use x509_parser::extensions::GeneralName as G;
    match g {
        G::DNSName(s) => s.to_string(),
        G::IPAddress(b) => match b.len() {
            4 => std::net::Ipv4Addr::new(b[0], b[1], b[2], b[3]).to_string(),
            16 => {
                let mut a = [0u8; 16];
                a.copy_from_slice(b);
                std::net::Ipv6Addr::from(a).to_string()
            }
            _ => g.to_string(),
        },
        other => other.to_string(),
    }
}

fn subject_cn(x: &X509Certificate<'_>) -> Option<String> {
    x.subject().iter_common_name().next().and_then(|a| a.as_str().ok()).map(String::from)
}

/// `certs show`: one block per certificate.
pub fn show(path: &Path, ca: Option<&Path>) -> Result<String> {
    let (files, ca_path) = if path.is_dir() {
        let mut v: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("reading {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "pem"))
            .collect();
        v.sort();
        (v, ca.map(Path::to_path_buf).unwrap_or_else(|| path.join("ca.pem")))
    } else {
        let ca = ca
            .map(Path::to_path_buf)
            .unwrap_or_else(|| path.parent().unwrap_or(Path::new(".")).join("ca.pem"));
        (vec![path.to_path_buf()], ca)
    };
    let ca_der =
        read(&ca_path).ok().and_then(|t| pem_certs(&t, &ca_path).ok()).map(|mut v| v.remove(0));
    let ca_x = ca_der.as_ref().and_then(|d| X509Certificate::from_der(d).ok().map(|(_, x)| x));
    let mut out = String::new();
    match &ca_der {
        Some(d) => out.push_str(&format!(
            "CA {} fingerprint (SHA-256) {}\n",
            ca_path.display(),
            fingerprint(d)
        )),
        None => {
            out.push_str(&format!("CA {}: not found or not a certificate\n", ca_path.display()))
        }
    }
    let now = time::OffsetDateTime::now_utc().unix_timestamp();
    for f in files {
        let text = read(&f)?;
        let der = pem_certs(&text, &f)?.remove(0);
        let (_, x) = X509Certificate::from_der(&der)
            .map_err(|e| anyhow::anyhow!("{}: not an X.509 certificate: {e}", f.display()))?;
        let cn = subject_cn(&x).unwrap_or_default();
        let (role, host) = match parse_common_name(&cn) {
            Some((r, h)) => (r.to_string(), h.to_string()),
            None if x.is_ca() => ("CA".into(), "-".into()),
            None => ("?".into(), "?".into()),
        };
        let na = x.validity().not_after.timestamp();
        let days_left = (na - now) as f64 / 86400.0;
        let signed = match &ca_x {
            Some(_) if Some(&der) == ca_der.as_ref() => "self (this is the CA)".to_string(),
            Some(c) => {
                if x.verify_signature(Some(c.public_key())).is_ok() {
                    "yes".into()
                } else {
                    "NO".into()
                }
            }
            None => "unknown (no CA)".into(),
        };
        let sans: Vec<String> = x
            .subject_alternative_name()
            .ok()
            .flatten()
            .map(|s| s.value.general_names.iter().map(general_name).collect())
            .unwrap_or_default();
        out.push_str(&format!(
            "{}\n  subject     {}\n  host        {host}\n  role        {role}\n  names       {}\n  expires     {} ({})\n  signed by CA {signed}\n  fingerprint {}\n",
            f.display(),
            x.subject(),
            if sans.is_empty() { "-".into() } else { sans.join(", ") },
            x.validity().not_after,
            if days_left < 0.0 { "EXPIRED".to_string() } else { format!("in {days_left:.0} days") },
            fingerprint(&der),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A fresh directory (removed with the guard) and a path inside it that does not exist
    /// yet, for the CA.
    fn tmp() -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("ca");
        (d, p)
    }

    fn files(d: &Path, host: &str) -> TlsFiles {
        TlsFiles {
            ca: Some(d.join("ca.pem")),
            cert: Some(d.join(format!("{host}.pem"))),
            key: Some(d.join(format!("{host}.key"))),
        }
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn a_ca_issues_certificates_that_check_and_every_wrong_one_is_named() {
        let (_g1, d) = tmp();
        let fp = init(&d, "test", 30).unwrap();
        assert_eq!(fp.len(), 32 * 3 - 1, "{fp}");
        assert_eq!(mode(&d.join("ca.key")), 0o600);
        assert_eq!(mode(&d), 0o700);
        assert!(init(&d, "test", 30).unwrap_err().to_string().contains("already holds a CA"));
        issue(&d, "a", Role::Learner, &["127.0.0.1".into(), "a.example".into()], 10).unwrap();
        issue(&d, "b", Role::Actors, &[], 10).unwrap();
        assert_eq!(mode(&d.join("b.key")), 0o600);
        assert!(issue(&d, "b", Role::Actors, &[], 10).is_err(), "no silent reissue");
        assert!(issue(&d, "b@c", Role::Actors, &[], 10).is_err(), "no @ in host names");

        let id = check_identity(&files(&d, "a"), Role::Learner).unwrap();
        assert_eq!((id.common_name.as_str(), id.host.as_str()), ("learner@a", "a"));
        assert_eq!(id.ca_fingerprint, fp);
        let id = check_identity(&files(&d, "b"), Role::Actors).unwrap();
        assert_eq!(id.role, Role::Actors);

        let err = |f: &TlsFiles, r: Role| format!("{:#}", check_identity(f, r).unwrap_err());
        assert!(err(&files(&d, "b"), Role::Learner).contains("role actors"));
        let (_g2, d2) = tmp();
        init(&d2, "other", 30).unwrap();
        let foreign = TlsFiles { ca: Some(d2.join("ca.pem")), ..files(&d, "b") };
        assert!(err(&foreign, Role::Actors).contains("was not issued by the CA"));
        // A bundle of both CAs accepts it.
        let both = d2.join("both.pem");
        let text = read(&d.join("ca.pem")).unwrap() + &read(&d2.join("ca.pem")).unwrap();
        std::fs::write(&both, text).unwrap();
        check_identity(&TlsFiles { ca: Some(both), ..files(&d, "b") }, Role::Actors).unwrap();
        let swapped = TlsFiles { key: Some(d.join("a.key")), ..files(&d, "b") };
        assert!(err(&swapped, Role::Actors).contains("is not the key of"));
        let missing = TlsFiles { cert: None, ..files(&d, "b") };
        assert!(err(&missing, Role::Actors).contains("missing --cert"));
        let gone = TlsFiles { cert: Some(d.join("nope.pem")), ..files(&d, "b") };
        assert!(err(&gone, Role::Actors).contains("nope.pem"));
        std::fs::write(d2.join("junk.pem"), "not a certificate\n").unwrap();
        let junk = TlsFiles { cert: Some(d2.join("junk.pem")), ..files(&d, "b") };
        assert!(err(&junk, Role::Actors).contains("holds no certificate"));
        let not_ca = TlsFiles { ca: Some(d.join("b.pem")), ..files(&d, "b") };
        assert!(err(&not_ca, Role::Actors).contains("not a CA"));
        std::fs::set_permissions(d.join("b.key"), std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(err(&files(&d, "b"), Role::Actors).contains("readable by others"));

        let out = show(&d, None).unwrap();
        assert!(out.contains(&format!("fingerprint (SHA-256) {fp}")), "{out}");
        assert!(out.contains("role        learner") && out.contains("host        a"), "{out}");
        assert!(out.contains("127.0.0.1") && out.contains("a.example"), "{out}");
        assert!(out.contains("signed by CA yes"), "{out}");
        assert!(out.contains("in 10 days") || out.contains("in 9 days"), "{out}");
        let out = show(&d.join("b.pem"), Some(&d2.join("ca.pem"))).unwrap();
        assert!(out.contains("signed by CA NO"), "{out}");
    }

    #[test]
    fn common_names_carry_role_and_host() {
        assert_eq!(common_name(Role::Actors, "b"), "actors@b");
        assert_eq!(parse_common_name("learner@10.0.0.1"), Some((Role::Learner, "10.0.0.1")));
        for bad in ["b", "actors@", "root@b", "actors@b/c", "actors@b@c", "learner.example.com"] {
            assert_eq!(parse_common_name(bad), None, "{bad}");
        }
    }
}
