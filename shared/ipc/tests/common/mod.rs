#![allow(dead_code)]
//! Test helpers: find the files a domain left in /dev/shm and /tmp/iceoryx2 (read only).

use std::path::Path;

/// (path, size) of every file whose name starts with `prefix` under /dev/shm and
/// /tmp/iceoryx2 (recursively).
pub fn domain_files(prefix: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        walk(Path::new(root), prefix, &mut out);
    }
    out
}

fn walk(dir: &Path, prefix: &str, out: &mut Vec<(String, u64)>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            let len = e.metadata().map(|m| m.len()).unwrap_or(0);
            out.push((p.display().to_string(), len));
        }
    }
}

/// Total bytes of the domain's files in /dev/shm.
pub fn shm_bytes(prefix: &str) -> u64 {
    domain_files(prefix).iter().filter(|(p, _)| p.starts_with("/dev/shm")).map(|(_, s)| s).sum()
}
