//! `layerguard certs`: the certificates of a cell's authenticated bus.
//!
//! One CA per cell, and one certificate per party whose common name is the party: the six
//! services, the `router`, the `planner` (`layerguard job send`) and the `observer` (the
//! demo's watcher and read-only tools). The router's ACL (`deploy/zenoh/router.json5`) grants
//! each common name only its own outputs; the sessions load them with `--certs DIR`
//! ([`layerguard_runtime::net::tls_keys`]). Keys are ECDSA P-256, written mode 0600; the CA's
//! key stays in the directory so a lost certificate can be reissued (`--reissue`), and
//! should be moved offline once the cell runs.

use std::fs;
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::Context;
use layerguard_wire::CellId;
use layerguard_wire::time::civil_from_days;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, date_time_ymd,
};

/// Every party with a certificate, by common name.
pub const PARTIES: [&str; 12] = [
    "router",
    "robot-io",
    "profiler",
    "pose-fusion",
    "cleaning",
    "inspector",
    "alerting",
    "viewer",
    "planner",
    "observer",
    "recorder",
    "replay",
];

/// Arguments of `layerguard certs`.
#[derive(clap::Args)]
pub struct Args {
    /// Directory to write ca.pem, ca.key and <party>.pem/.key into (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The cell these certificates are for (the CA's name and every certificate's OU).
    #[arg(long, default_value = "cell-1")]
    cell: String,
    /// A name or address the services reach the router by (repeatable), besides
    /// localhost and 127.0.0.1; e.g. --host zenohd --host 10.0.0.2.
    #[arg(long, value_name = "NAME")]
    host: Vec<String>,
    /// Days the certificates are valid.
    #[arg(long, default_value_t = 825)]
    days: u32,
    /// Keep the CA in DIR and issue the parties' certificates again (after a key was lost).
    #[arg(long)]
    reissue: bool,
}

/// Writes the CA and every party's certificate.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let cell = CellId::new(&args.cell)?;
    let mut hosts = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
    hosts.extend(args.host.iter().cloned());
    write_all(&args.out, &cell, &hosts, args.days, args.reissue)?;
    println!(
        "Wrote the CA of cell {cell} and the certificates of {} to {} (router names: {}).",
        PARTIES.join(", "),
        args.out.display(),
        hosts.join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

/// Makes (or, with `reissue`, reuses) the CA in `dir` and issues every party's certificate.
/// The router's certificate names `hosts`. Refuses to replace an existing CA.
pub fn write_all(
    dir: &Path,
    cell: &CellId,
    hosts: &[String],
    days: u32,
    reissue: bool,
) -> anyhow::Result<()> {
    anyhow::ensure!(days > 0, "--days must be at least 1");
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (ca_pem, ca_key) = (dir.join("ca.pem"), dir.join("ca.key"));
    let (ca_params, key) = if reissue {
        let key = fs::read_to_string(&ca_key)
            .with_context(|| format!("--reissue needs the CA's key {}", ca_key.display()))?;
        let key = KeyPair::from_pem(&key).context("the CA's key does not load")?;
        (ca_params(cell, days)?, key)
    } else {
        anyhow::ensure!(
            !ca_pem.exists(),
            "{} exists: a new CA would lock out every certificate it signed (use --reissue \
             to issue the parties' certificates again under it)",
            ca_pem.display()
        );
        let key = KeyPair::generate()?;
        let params = ca_params(cell, days)?;
        write(&ca_pem, params.self_signed(&key)?.pem().as_bytes(), 0o644)?;
        write(&ca_key, key.serialize_pem().as_bytes(), 0o600)?;
        (params, key)
    };
    let ca = Issuer::new(ca_params, key);
    for party in PARTIES {
        let names = if party == "router" {
            hosts.to_vec()
        } else {
            vec![party.to_owned()]
        };
        let mut params = CertificateParams::new(names)?;
        params.distinguished_name.push(DnType::CommonName, party);
        params
            .distinguished_name
            .push(DnType::OrganizationalUnitName, cell.as_str());
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Every party is a TLS client of the router; the router also serves.
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ClientAuth,
            ExtendedKeyUsagePurpose::ServerAuth,
        ];
        set_validity(&mut params, days);
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &ca)?;
        write(
            &dir.join(format!("{party}.pem")),
            cert.pem().as_bytes(),
            0o644,
        )?;
        write(
            &dir.join(format!("{party}.key")),
            key.serialize_pem().as_bytes(),
            0o600,
        )?;
    }
    Ok(())
}

fn ca_params(cell: &CellId, days: u32) -> anyhow::Result<CertificateParams> {
    let mut params = CertificateParams::new(Vec::<String>::new())?;
    params
        .distinguished_name
        .push(DnType::CommonName, format!("layerguard {cell} CA"));
    params
        .distinguished_name
        .push(DnType::OrganizationalUnitName, cell.as_str());
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    set_validity(&mut params, days);
    Ok(params)
}

/// Sets `params` valid from yesterday (a clock a little behind) to `days` from today.
fn set_validity(params: &mut CertificateParams, days: u32) {
    let today = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    let day = |n: i64| {
        let (y, m, d) = civil_from_days(n);
        date_time_ymd(y as i32, m, d)
    };
    params.not_before = day(today - 1);
    params.not_after = day(today + i64::from(days));
}

fn write(path: &Path, bytes: &[u8], mode: u32) -> anyhow::Result<()> {
    let mut f = fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.write_all(bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_ca_is_refused_and_reissue_keeps_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let cell = CellId::new("c1").unwrap();
        write_all(dir.path(), &cell, &["localhost".into()], 10, false).unwrap();
        let ca = fs::read_to_string(dir.path().join("ca.pem")).unwrap();
        let robot = fs::read_to_string(dir.path().join("robot-io.pem")).unwrap();
        let err = write_all(dir.path(), &cell, &[], 10, false).unwrap_err();
        assert!(err.to_string().contains("exists"), "{err}");
        write_all(dir.path(), &cell, &[], 10, true).unwrap();
        assert_eq!(fs::read_to_string(dir.path().join("ca.pem")).unwrap(), ca);
        assert_ne!(
            fs::read_to_string(dir.path().join("robot-io.pem")).unwrap(),
            robot
        );
        let mode = fs::metadata(dir.path().join("alerting.key")).unwrap();
        assert_eq!(
            std::os::unix::fs::PermissionsExt::mode(&mode.permissions()) & 0o777,
            0o600
        );
    }
}
