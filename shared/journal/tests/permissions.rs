//! Access: owner-only files and directory whatever the umask, and refusal of directories
//! others could have tampered with. Its own test binary, because it changes the process umask.

mod common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};

use common::{TempDir, measurement, prior};
use wtm_journal::{Journal, JournalError, JournalOptions};

const CELLS: usize = 400;

fn mode(path: &std::path::Path) -> u32 {
    std::fs::symlink_metadata(path).expect("stat").mode() & 0o7777
}

fn set_mode(path: &std::path::Path, m: u32) {
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(m)).expect("chmod");
}

#[test]
fn created_files_are_0600_and_the_dir_0700_even_with_umask_0() {
    // SAFETY: umask has no preconditions; it is process-wide, hence this test's own binary.
    let old = unsafe { libc::umask(0) };
    let tmp = TempDir::new("perm");
    let p = prior(CELLS);
    let opts = JournalOptions { snapshot_every: 3, max_readings: 64 };
    let (mut j, rec) = Journal::open(tmp.journal(), &p, opts).expect("open");
    let mut live = rec.cells;
    for seq in 1..=7 {
        let m = measurement(1, seq, CELLS, 50);
        j.append_and_fuse(&m.as_journal(), &mut live).expect("append");
        j.maybe_snapshot(&live).expect("snapshot");
    }
    // Damaged-data copies are owner-only too.
    let seg = j.current_segment().0.to_path_buf();
    drop(j);
    std::fs::OpenOptions::new()
        .append(true)
        .open(&seg)
        .and_then(|mut f| std::io::Write::write_all(&mut f, b"WTMJ"))
        .expect("partial record");
    let (_j, rec) = Journal::open(tmp.journal(), &p, opts).expect("reopen");
    assert_eq!(rec.dropped.len(), 1);
    // SAFETY: as above.
    unsafe { libc::umask(old) };

    assert_eq!(mode(&tmp.journal()), 0o700);
    let mut n = 0;
    for e in std::fs::read_dir(tmp.journal()).expect("list") {
        let path = e.expect("entry").path();
        assert_eq!(mode(&path), 0o600, "{}", path.display());
        n += 1;
    }
    assert!(n >= 5, "lock, snapshots, segments, damaged copy: {n} files");
}

#[test]
fn group_or_world_writable_dir_is_refused_with_a_clear_error() {
    let p = prior(CELLS);
    for m in [0o777, 0o770, 0o702, 0o1777] {
        let tmp = TempDir::new("writable");
        std::fs::create_dir(tmp.journal()).expect("mkdir");
        set_mode(&tmp.journal(), m);
        let err = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect_err("insecure");
        println!("{err}");
        assert!(matches!(err, JournalError::InsecureDir { .. }), "{m:o}: {err}");
        assert!(err.to_string().contains("writable by group or others"));
        assert_eq!(mode(&tmp.journal()), m, "left as found");
    }
}

#[test]
fn readable_dir_and_files_are_tightened_with_a_warning() {
    let tmp = TempDir::new("readable");
    let p = prior(CELLS);
    let (mut j, _) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("open");
    j.append(&measurement(2, 1, CELLS, 10).as_journal()).expect("append");
    let seg = j.current_segment().0.to_path_buf();
    drop(j);
    set_mode(&tmp.journal(), 0o755);
    set_mode(&seg, 0o644);
    let (_j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("reopen");
    assert_eq!(rec.warnings.len(), 2, "{rec}");
    assert_eq!(mode(&tmp.journal()), 0o700);
    assert_eq!(mode(&seg), 0o600);
}

#[test]
fn symlinked_dir_and_files_are_refused() {
    let tmp = TempDir::new("symlink");
    let p = prior(CELLS);
    let real = tmp.root().join("real");
    std::fs::create_dir(&real).expect("mkdir");
    set_mode(&real, 0o700);
    std::os::unix::fs::symlink(&real, tmp.journal()).expect("symlink");
    let err = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect_err("symlink dir");
    assert!(matches!(err, JournalError::InsecureDir { .. }), "{err}");

    let other = tmp.root().join("elsewhere.bin");
    std::fs::write(&other, b"").expect("write");
    std::os::unix::fs::symlink(&other, real.join("log-00000000000000000001.bin")).expect("symlink");
    let err = Journal::open(&real, &p, JournalOptions::default()).expect_err("symlink file");
    assert!(matches!(err, JournalError::InsecureFile { .. }), "{err}");
}

#[test]
fn dir_owned_by_another_user_is_refused() {
    // SAFETY: no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to chown a directory to another user");
        return;
    }
    let tmp = TempDir::new("foreign");
    std::fs::create_dir(tmp.journal()).expect("mkdir");
    set_mode(&tmp.journal(), 0o700);
    std::os::unix::fs::chown(tmp.journal(), Some(54321), Some(54321)).expect("chown");
    let err = Journal::open(tmp.journal(), &prior(CELLS), JournalOptions::default()).expect_err("foreign");
    println!("{err}");
    assert!(matches!(err, JournalError::ForeignOwner { owner: 54321, .. }), "{err}");
}

/// `open_under`: every directory from the tree's top down to the journal is created 0700
/// whatever the umask (umask 000 here), and one that others can write, anywhere in the tree,
/// refuses the journal and is left as found.
#[test]
fn the_whole_tree_from_its_top_is_owner_only_and_checked() {
    let p = prior(CELLS);
    let tmp = TempDir::new("tree");
    let top = tmp.root().join("wheretomap-domain");
    let dir = top.join("state").join("journal");
    // SAFETY: umask has no preconditions; it is process-wide, hence this test's own binary.
    let old = unsafe { libc::umask(0) };
    let opened = Journal::open_under(&top, &dir, &p, JournalOptions::default());
    // SAFETY: as above.
    unsafe { libc::umask(old) };
    let (j, _) = opened.expect("open under a new tree");
    drop(j);
    for d in [&top, &top.join("state"), &dir] {
        assert_eq!(mode(d), 0o700, "{}", d.display());
    }

    // A level others could write, at the top or in the middle: refused, nothing changed.
    for (level, m) in [(top.clone(), 0o777), (top.join("state"), 0o775), (top.clone(), 0o1777)] {
        set_mode(&level, m);
        let err = Journal::open_under(&top, &dir, &p, JournalOptions::default()).expect_err("insecure tree");
        assert!(matches!(&err, JournalError::InsecureDir { path, .. } if *path == level), "{m:o}: {err}");
        assert!(err.to_string().contains("writable by group or others"), "{err}");
        assert_eq!(mode(&level), m, "left as found");
        set_mode(&level, 0o700);
    }
    // Readable by others: tightened, with a warning naming the directory.
    set_mode(&top, 0o755);
    let (_j, rec) = Journal::open_under(&top, &dir, &p, JournalOptions::default()).expect("tightened");
    assert_eq!(mode(&top), 0o700);
    assert!(rec.warnings.iter().any(|w| w.contains("wheretomap-domain")), "{:?}", rec.warnings);
    drop(_j);

    // A symbolic link in the tree is refused; a journal outside its top is an error.
    let elsewhere = tmp.root().join("elsewhere");
    std::fs::create_dir(&elsewhere).expect("mkdir");
    set_mode(&elsewhere, 0o700);
    let linked = tmp.root().join("linked-top");
    std::os::unix::fs::symlink(&elsewhere, &linked).expect("symlink");
    let err = Journal::open_under(&linked, linked.join("journal"), &p, JournalOptions::default())
        .expect_err("a link at the top");
    assert!(err.to_string().contains("symbolic link"), "{err}");
    let err = Journal::open_under(&top, &elsewhere, &p, JournalOptions::default()).expect_err("outside");
    assert!(matches!(err, JournalError::InvalidOptions(_)), "{err}");
}
