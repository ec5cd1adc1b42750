//! `wheretomap clean`: removes what process sets that died without stopping left in shared
//! memory.
//!
//! A supervisor that stops (or gets SIGINT/SIGTERM) removes every resource of its domain, and
//! one started again in the same domain cleans what a killed run left there. But `launch`
//! picks a fresh unique domain by default (`wtm_<pid>_<nanos>_<n>`), so after a supervisor
//! was SIGKILLed or the machine lost power mid-run, nothing would ever start in that domain
//! again: its belief segments (tens of MB for an 800 x 800 map) would stay in `/dev/shm`,
//! which is RAM, until reboot. This sweep finds them.
//!
//! Safety, per domain:
//! - the cleanup goes through iceoryx2 ([`wtm_ipc::remove_domain_resources`]: dead nodes'
//!   resources, then orphan services, then the node counter), never by deleting files, and
//!   it touches nothing while any node of the domain is alive;
//! - a domain found by its name (no `--domain` given) is swept only if the process that made
//!   the name (its `<pid>`) is gone, so a set that is starting up (files created, no node
//!   registered yet) is never swept under it.

use std::fmt;

use serde::Serialize;

/// Where POSIX shared memory lives on Linux.
const SHM_DIR: &str = "/dev/shm";

/// What the sweep did with one domain.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum SweepOutcome {
    /// Every node was dead: their resources, the orphan services and the node counter were
    /// removed.
    Removed {
        /// Dead nodes cleaned.
        dead_nodes: usize,
        /// Orphan services removed.
        services: usize,
        /// Files of half-created dead nodes iceoryx2 could not clean, removed by hand.
        node_files: usize,
    },
    /// `--dry-run`: it would have been cleaned (no node alive).
    WouldRemove,
    /// Some node of the domain is alive: left alone.
    InUse {
        /// Live nodes.
        alive: usize,
    },
    /// The process whose id is in the domain's name is still running: left alone.
    CreatorAlive {
        /// That process.
        pid: u32,
    },
    /// The domain could not be inspected or cleaned.
    Failed {
        /// Why.
        detail: String,
    },
}

/// One domain's line of the sweep report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct DomainSweep {
    /// The domain.
    pub domain: String,
    /// What happened.
    #[serde(flatten)]
    pub outcome: SweepOutcome,
    /// Its files in `/dev/shm` before the sweep.
    pub files_before: usize,
    /// Its files in `/dev/shm` after the sweep.
    pub files_after: usize,
}

impl fmt::Display for DomainSweep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let files = format!("{} file(s) in {SHM_DIR} -> {}", self.files_before, self.files_after);
        match &self.outcome {
            SweepOutcome::Removed { dead_nodes, services, node_files } => write!(
                f,
                "{}: removed ({dead_nodes} dead node(s), {services} orphan service(s), {node_files} stale node file(s); {files})",
                self.domain
            ),
            SweepOutcome::WouldRemove => {
                write!(f, "{}: would be removed (no live node; {files})", self.domain)
            }
            SweepOutcome::InUse { alive } => {
                write!(f, "{}: in use by {alive} live node(s), left alone", self.domain)
            }
            SweepOutcome::CreatorAlive { pid } => {
                write!(f, "{}: the process that named it (pid {pid}) is running, left alone", self.domain)
            }
            SweepOutcome::Failed { detail } => write!(f, "{}: not cleaned: {detail}", self.domain),
        }
    }
}

/// The domains named like [`wtm_ipc::unique_domain_name`]'s `wtm_<pid>_<hex>_<n>` that have
/// files in `/dev/shm`, sorted, each with the pid from its name.
pub fn unique_domains_in_shm() -> Vec<(String, u32)> {
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else { return Vec::new() };
    let mut found: Vec<(String, u32)> =
        dir.flatten().filter_map(|e| parse_unique_domain(&e.file_name().to_string_lossy())).collect();
    found.sort();
    found.dedup();
    found
}

/// `wtm_<pid>_<hex>_<n>` at the start of a file name followed by `_`: the domain and pid.
fn parse_unique_domain(file: &str) -> Option<(String, u32)> {
    let mut parts = file.splitn(5, '_');
    let (tag, pid, nanos, n, rest) =
        (parts.next()?, parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let ok = tag == "wtm"
        && digits(pid)
        && !nanos.is_empty()
        && nanos.bytes().all(|b| b.is_ascii_hexdigit())
        && digits(n)
        && !rest.is_empty();
    if !ok {
        return None;
    }
    let pid = pid.parse().ok()?;
    Some((format!("{tag}_{pid}_{nanos}_{n}"), pid))
}

/// Whether process `pid` exists (`kill(pid, 0)`; a process of another user counts).
fn process_exists(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else { return false };
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Sweeps each domain (see the module docs). `creators` gives, for a domain found by its
/// name, the pid to check first; `None` (a domain named by the user) skips that check.
pub fn sweep_domains(domains: &[(String, Option<u32>)], dry_run: bool) -> Vec<DomainSweep> {
    domains
        .iter()
        .map(|(domain, creator)| {
            let files_before = super::domain_shm_files(domain).len();
            let outcome = sweep_one(domain, *creator, dry_run);
            let files_after = super::domain_shm_files(domain).len();
            DomainSweep { domain: domain.clone(), outcome, files_before, files_after }
        })
        .collect()
}

fn sweep_one(domain: &str, creator: Option<u32>, dry_run: bool) -> SweepOutcome {
    if let Some(pid) = creator
        && process_exists(pid)
    {
        return SweepOutcome::CreatorAlive { pid };
    }
    let failed = |e: wtm_ipc::IpcError| SweepOutcome::Failed { detail: e.to_string() };
    let config = match wtm_ipc::config_for_domain(domain) {
        Ok(c) => c,
        Err(e) => return failed(e),
    };
    if dry_run {
        return match wtm_ipc::live_nodes(&config) {
            Ok(alive) if alive.is_empty() => SweepOutcome::WouldRemove,
            Ok(alive) => SweepOutcome::InUse { alive: alive.len() },
            Err(e) => failed(e),
        };
    }
    match wtm_ipc::remove_domain_resources(&config) {
        Ok(c) => SweepOutcome::Removed {
            dead_nodes: c.dead_nodes_cleaned,
            services: c.services_removed,
            node_files: c.stale_node_files_removed,
        },
        Err(wtm_ipc::IpcError::DomainInUse { alive }) => SweepOutcome::InUse { alive },
        Err(e) => failed(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_only_unique_domain_names() {
        assert_eq!(
            parse_unique_domain("wtm_18580_18f0f38dade1f630_0_9204dd_node.0_10_0.global_mgmt"),
            Some(("wtm_18580_18f0f38dade1f630_0".into(), 18580))
        );
        let name = wtm_ipc::unique_domain_name();
        let (domain, pid) = parse_unique_domain(&format!("{name}_x.data")).expect("own format");
        assert_eq!((domain.as_str(), pid), (name.as_str(), std::process::id()));
        for other in [
            "wtmt_alloc_24678_691450942_0354a2_1.data",
            "wtm_abc_18f0_0_x",
            "wtm_1_xyz_0_x",
            "wtm_1_18f0_0",
            "wtm_1_18f0__x",
            "mission_1_2_3_x",
            "",
        ] {
            assert_eq!(parse_unique_domain(other), None, "{other}");
        }
    }

    #[test]
    fn this_process_exists_and_a_reaped_one_does_not() {
        assert!(process_exists(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().expect("spawn true");
        let pid = child.id();
        child.wait().expect("reap");
        assert!(!process_exists(pid));
        assert!(!process_exists(0));
    }
}
