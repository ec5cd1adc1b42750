//! Owner-only files and directories, directory fsync, the single-writer lock.

use std::fs::{self, DirBuilder, File, OpenOptions, Permissions};
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::os::unix::io::AsRawFd;
use std::path::Path;

use crate::JournalError;

/// Mode of the journal directory.
pub(crate) const DIR_MODE: u32 = 0o700;
/// Mode of every journal file.
pub(crate) const FILE_MODE: u32 = 0o600;

pub(crate) fn io_err(op: &'static str, path: &Path, source: io::Error) -> JournalError {
    JournalError::Io { op, path: path.to_path_buf(), source }
}

/// The effective user id of this process.
pub(crate) fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Creates `dir` (and missing parents, 0700 before the umask) owner-only if it does not
/// exist, then opens it without
/// following a symbolic link and checks, on the opened handle, that it is a directory owned
/// by this user and not writable by group or others. Group/other read or search bits are
/// removed (with a warning). Returns the open directory handle (used for directory fsync).
pub(crate) fn secure_dir(dir: &Path, warnings: &mut Vec<String>) -> Result<File, JournalError> {
    match fs::symlink_metadata(dir) {
        Ok(md) if md.file_type().is_symlink() => {
            return Err(JournalError::InsecureDir {
                path: dir.to_path_buf(),
                reason: "it is a symbolic link (which could be redirected); give the real directory".into(),
            });
        }
        Ok(md) if !md.is_dir() => return Err(JournalError::NotADirectory { path: dir.to_path_buf() }),
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            // Missing parents are created too (0700 before the umask); `secure_tree` creates
            // and checks each level itself, top first.
            DirBuilder::new()
                .recursive(true)
                .mode(DIR_MODE)
                .create(dir)
                .map_err(|e| io_err("create directory", dir, e))?;
            // The umask may have removed bits we need (0700 can only lose bits to it, never
            // gain any); set the mode explicitly so the owner can open it.
            fs::set_permissions(dir, Permissions::from_mode(DIR_MODE))
                .map_err(|e| io_err("chmod directory", dir, e))?;
            // Make the new directory's entry durable in its parent.
            if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
                File::open(parent)
                    .and_then(|p| p.sync_all())
                    .map_err(|e| io_err("fsync parent directory", parent, e))?;
            }
        }
        Err(e) => return Err(io_err("stat directory", dir, e)),
    }
    let handle = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_DIRECTORY | libc::O_NOFOLLOW)
        .open(dir)
        .map_err(|e| io_err("open directory", dir, e))?;
    let md = handle.metadata().map_err(|e| io_err("stat directory", dir, e))?;
    let me = euid();
    if md.uid() != me {
        return Err(JournalError::ForeignOwner { path: dir.to_path_buf(), owner: md.uid(), euid: me });
    }
    let mode = md.mode() & 0o7777;
    if mode & 0o022 != 0 {
        return Err(JournalError::InsecureDir {
            path: dir.to_path_buf(),
            reason: format!(
                "it has mode {mode:04o}, writable by group or others, so its contents may have been \
                 tampered with; check them, then `chmod 700` it"
            ),
        });
    }
    if mode & 0o077 != 0 {
        warnings.push(format!("journal directory {} had mode {mode:04o}; set to 0700", dir.display()));
    }
    if mode != DIR_MODE {
        handle
            .set_permissions(Permissions::from_mode(DIR_MODE))
            .map_err(|e| io_err("chmod directory", dir, e))?;
    }
    Ok(handle)
}

/// [`secure_dir`] for every directory from `top` down to `dir` (`dir` = `top`, or below it),
/// in order, so each one is owner-only and checked before anything is created inside it.
/// Returns the handle of `dir`.
pub(crate) fn secure_tree(top: &Path, dir: &Path, warnings: &mut Vec<String>) -> Result<File, JournalError> {
    let mut handle = secure_dir(top, warnings)?;
    let Ok(rest) = dir.strip_prefix(top) else {
        return Err(JournalError::InvalidOptions("the journal directory must lie inside its tree's top"));
    };
    let mut at = top.to_path_buf();
    for part in rest.components() {
        match part {
            std::path::Component::Normal(name) => at.push(name),
            _ => {
                return Err(JournalError::InsecureDir {
                    path: dir.to_path_buf(),
                    reason: "the path below the tree's top has `..` or `.` components; give a plain path"
                        .into(),
                });
            }
        }
        handle = secure_dir(&at, warnings)?;
    }
    Ok(handle)
}

/// Checks an existing journal file: a regular file (not a link) owned by this user. Tightens
/// its mode to 0600 with a warning if group or others had any access.
pub(crate) fn check_file(path: &Path, warnings: &mut Vec<String>) -> Result<(), JournalError> {
    let md = fs::symlink_metadata(path).map_err(|e| io_err("stat", path, e))?;
    if !md.file_type().is_file() {
        return Err(JournalError::InsecureFile {
            path: path.to_path_buf(),
            reason: "not a regular file (a symbolic link or special file)".into(),
        });
    }
    let me = euid();
    if md.uid() != me {
        return Err(JournalError::ForeignOwner { path: path.to_path_buf(), owner: md.uid(), euid: me });
    }
    let mode = md.mode() & 0o7777;
    if mode != FILE_MODE {
        if mode & 0o077 != 0 {
            warnings.push(format!("journal file {} had mode {mode:04o}; set to 0600", path.display()));
        }
        fs::set_permissions(path, Permissions::from_mode(FILE_MODE)).map_err(|e| io_err("chmod", path, e))?;
    }
    Ok(())
}

/// Opens (creating if needed) a file read-write, owner-only whatever the umask, never
/// following a symbolic link. `create_new` refuses an existing file.
pub(crate) fn open_file(path: &Path, create_new: bool, truncate: bool) -> Result<File, JournalError> {
    let mut o = OpenOptions::new();
    o.read(true).write(true).mode(FILE_MODE).custom_flags(libc::O_NOFOLLOW);
    if create_new {
        o.create_new(true);
    } else {
        o.create(true).truncate(truncate);
    }
    let f = o.open(path).map_err(|e| io_err("open", path, e))?;
    // fchmod: the mode given to open() is reduced by the umask.
    f.set_permissions(Permissions::from_mode(FILE_MODE)).map_err(|e| io_err("chmod", path, e))?;
    Ok(f)
}

/// Opens an existing file read-only without following a symbolic link.
pub(crate) fn open_read(path: &Path) -> Result<File, JournalError> {
    OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| io_err("open", path, e))
}

/// fsync of a directory, so that file creations, renames and deletions in it are durable.
pub(crate) fn sync_dir(handle: &File, dir: &Path) -> Result<(), JournalError> {
    handle.sync_all().map_err(|e| io_err("fsync directory", dir, e))
}

/// Takes the exclusive, non-blocking advisory lock on `dir/lock`; held while the returned
/// file is open. The kernel drops it when the process dies, even by SIGKILL.
pub(crate) fn lock(dir: &Path, dir_handle: &File) -> Result<File, JournalError> {
    let path = dir.join("lock");
    let existed = path.exists();
    if existed {
        check_file(&path, &mut Vec::new())?;
    }
    let f = open_file(&path, false, false)?;
    if !existed {
        sync_dir(dir_handle, dir)?;
    }
    // SAFETY: flock on a valid, open file descriptor.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        let e = io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            return Err(JournalError::Locked { path });
        }
        return Err(io_err("flock", &path, e));
    }
    Ok(f)
}
