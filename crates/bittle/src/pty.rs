//! The emulator's serial port on Unix: a pseudo-terminal whose far end a symlink names, so
//! `tinydt drive --port LINK` (or any serial program) talks to the emulator as to a robot.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::link::Endpoint;
use crate::BittleError;

/// A pseudo-terminal whose far end (a symlink at `link`) looks like a robot's serial port.
/// The symlink is removed when this is dropped.
#[derive(Debug)]
pub struct PtyLink {
    master: File,
    /// Held open so the master never reads end-of-file between two clients.
    _slave: File,
    link: PathBuf,
    slave_path: PathBuf,
}

impl PtyLink {
    /// Creates the terminal pair, puts its far end in raw mode and points `link` at it. An
    /// existing `link` is replaced only if it is a symlink (a stale emulator's).
    pub fn create(link: &Path) -> Result<PtyLink, BittleError> {
        use nix::fcntl::{fcntl, FcntlArg, OFlag};
        use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt};
        use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
        let err = |what: &str, e: nix::Error| BittleError::Link {
            path: link.to_path_buf(),
            what: format!("{what}: {e}"),
        };
        match std::fs::symlink_metadata(link) {
            Ok(m) if m.file_type().is_symlink() => {
                std::fs::remove_file(link).map_err(|e| BittleError::Link {
                    path: link.to_path_buf(),
                    what: format!("cannot replace the old symlink: {e}"),
                })?;
            }
            Ok(_) => {
                return Err(BittleError::Link {
                    path: link.to_path_buf(),
                    what: "exists and is not a symlink; choose another --link path".into(),
                })
            }
            Err(_) => {}
        }
        let master =
            posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY).map_err(|e| err("posix_openpt", e))?;
        grantpt(&master).map_err(|e| err("grantpt", e))?;
        unlockpt(&master).map_err(|e| err("unlockpt", e))?;
        let slave_path = PathBuf::from(ptsname_r(&master).map_err(|e| err("ptsname", e))?);
        let slave = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&slave_path)
            .map_err(|e| BittleError::Link {
                path: slave_path.clone(),
                what: e.to_string(),
            })?;
        let mut t = tcgetattr(&slave).map_err(|e| err("tcgetattr", e))?;
        cfmakeraw(&mut t);
        tcsetattr(&slave, SetArg::TCSANOW, &t).map_err(|e| err("tcsetattr", e))?;
        let master: File = std::os::fd::OwnedFd::from(master).into();
        let flags = fcntl(&master, FcntlArg::F_GETFL).map_err(|e| err("fcntl", e))?;
        fcntl(
            &master,
            FcntlArg::F_SETFL(OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK),
        )
        .map_err(|e| err("fcntl", e))?;
        std::os::unix::fs::symlink(&slave_path, link).map_err(|e| BittleError::Link {
            path: link.to_path_buf(),
            what: format!("cannot create the symlink: {e}"),
        })?;
        Ok(PtyLink {
            master,
            _slave: slave,
            link: link.to_path_buf(),
            slave_path,
        })
    }

    /// The terminal the symlink points at (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The symlink.
    pub fn link(&self) -> &Path {
        &self.link
    }
}

impl Endpoint for PtyLink {
    fn name(&self) -> String {
        self.link.display().to_string()
    }

    /// Bytes the host wrote, without waiting.
    fn read_available(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self.master.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            // EIO: no far end open (cannot happen while we hold the slave, but harmless).
            Err(e) if e.raw_os_error() == Some(5) => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Writes what fits without waiting; returns how much. (A UART with nobody listening
    /// drops bytes too; the pty's buffer is a few kilobytes.)
    fn write_some(&mut self, data: &[u8]) -> std::io::Result<usize> {
        match self.master.write(data) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
    }
}
