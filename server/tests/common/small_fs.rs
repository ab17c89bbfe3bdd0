//! A small real filesystem for storage-fault tests: a tmpfs of a few MB mounted on a
//! fresh temporary directory (mounting needs root: the tests run as root here and in
//! CI, and fail, never skip, without it), lazily unmounted when dropped, also when
//! the test fails.

#![allow(dead_code)]

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A mounted tmpfs; unmounted (`umount -l`) and its mount point removed on drop.
pub struct SmallFs {
    path: PathBuf,
    dir: Option<tempfile::TempDir>,
}

impl SmallFs {
    /// Mounts a tmpfs of `size_mb` MB on a new temporary directory. Panics, naming
    /// the cause, if it cannot (not root, no mount permission).
    pub fn mount(size_mb: u32) -> Self {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().to_owned();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size_mb}m"), "tmpfs"])
            .arg(&path)
            .output()
            .expect("running mount");
        assert!(
            out.status.success(),
            "this test needs a small real filesystem: `mount -t tmpfs` on {} failed ({}): {}\
             (it must run as root, as it does in CI; uid here: {})",
            path.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim(),
            uid(),
        );
        Self {
            path,
            dir: Some(dir),
        }
    }

    /// The mount point.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The mount point as a `TempDir` (for `Lab::start_in`); the unmount stays with
    /// `self`. Only once.
    pub fn take_dir(&mut self) -> tempfile::TempDir {
        self.dir.take().expect("the directory is taken once")
    }

    /// Bytes free on the filesystem (`stat -f`: available blocks × block size).
    pub fn free_bytes(&self) -> u64 {
        let out = Command::new("stat")
            .args(["-f", "-c", "%a %S"])
            .arg(&self.path)
            .output()
            .expect("running stat");
        let text = String::from_utf8_lossy(&out.stdout);
        let mut it = text
            .split_whitespace()
            .map(|v| v.parse::<u64>().expect("a number"));
        let (blocks, size) = (it.next().expect("blocks"), it.next().expect("block size"));
        blocks * size
    }

    /// Writes a ballast file (real data, so tmpfs allocates it) until about
    /// `leave_bytes` are left free; returns its path. Deleting it frees the space.
    pub fn fill_leaving(&self, leave_bytes: u64) -> PathBuf {
        let path = self.path.join("ballast");
        let mut file = std::fs::File::create(&path).expect("the ballast file");
        let block = vec![0x5a_u8; 64 * 1024];
        while self.free_bytes() > leave_bytes + block.len() as u64 {
            file.write_all(&block).expect("writing the ballast");
            file.flush().expect("flushing the ballast");
        }
        path
    }

    /// Appends to the ballast file `path` until the filesystem has no room left.
    pub fn fill_up(&self, path: &Path) {
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .expect("the ballast file");
        let block = [0x5a_u8; 4096];
        loop {
            match file.write(&block) {
                Ok(0) => return,
                Ok(_) => {}
                Err(e) if e.raw_os_error() == Some(28) => return, // ENOSPC
                Err(e) => panic!("filling the ballast: {e}"),
            }
        }
    }
}

impl Drop for SmallFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.path).status();
        // The mount point itself, once nothing is mounted on it.
        let _ = std::fs::remove_dir(&self.path);
    }
}

/// The user id this process runs as (`id -u`).
fn uid() -> String {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|e| format!("unknown ({e})"))
}
