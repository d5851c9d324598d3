//! The bytes between host and robot: a [`Link`] is what [`crate::Robot`] talks through — a
//! serial port ([`SerialLink`]), or one end of an in-process pipe ([`memory_link`]) whose
//! other end an emulator serves ([`Endpoint`]), so a program can drive the emulated robot
//! without a pseudo-terminal, on any OS.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use crate::protocol::BAUD;
use crate::BittleError;

/// How long a read waits for bytes before it returns none (as a serial port's timeout).
pub const READ_WAIT: Duration = Duration::from_millis(20);

/// The host's end of a byte link to a robot.
pub trait Link: Write + Send {
    /// Its name in errors (a port's path).
    fn name(&self) -> &str;
    /// A second handle reading the same link, for a reader thread: its reads wait up to
    /// [`READ_WAIT`] and then return `Ok(0)` or a `TimedOut` error.
    fn reader(&mut self) -> io::Result<Box<dyn Read + Send>>;
}

/// A serial port at OpenCat's 115200 baud.
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
    path: String,
}

impl std::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLink")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl SerialLink {
    /// Opens `path` (nothing is written).
    pub fn open(path: &str) -> Result<SerialLink, BittleError> {
        let port = serialport::new(path, BAUD)
            .timeout(READ_WAIT)
            .open()
            .map_err(|e| open_error(path, e))?;
        Ok(SerialLink {
            port,
            path: path.into(),
        })
    }
}

impl Write for SerialLink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.port.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.port.flush()
    }
}

impl Link for SerialLink {
    fn name(&self) -> &str {
        &self.path
    }
    fn reader(&mut self) -> io::Result<Box<dyn Read + Send>> {
        Ok(Box::new(self.port.try_clone().map_err(io::Error::other)?))
    }
}

/// A serial port that cannot be opened, said as what to do about it.
fn open_error(path: &str, e: serialport::Error) -> BittleError {
    let what = match e.kind() {
        serialport::ErrorKind::NoDevice => format!("no such serial port, or it is busy ({e})"),
        serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => "no such serial port".into(),
        serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
            "permission denied (add yourself to the `dialout` group)".into()
        }
        _ if e.to_string().contains("busy") => {
            "busy: another program has it open (a serial monitor, Petoi's app?)".into()
        }
        _ => e.to_string(),
    };
    BittleError::Serial {
        path: path.into(),
        what,
    }
}

/// The robot's end of a link, as an emulator serves it: reads and writes that never wait.
pub trait Endpoint {
    /// Its name in errors.
    fn name(&self) -> String;
    /// Reads what has arrived (0: nothing yet).
    fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize>;
    /// Writes what fits now; returns how much.
    fn write_some(&mut self, data: &[u8]) -> io::Result<usize>;
}

/// One direction of an in-process pipe, bounded like a serial driver's buffer.
#[derive(Debug, Default)]
struct Pipe {
    bytes: Mutex<(VecDeque<u8>, bool)>,
    ready: Condvar,
}

/// Bytes a [`memory_link`] direction holds before writes wait (a serial driver's buffer).
const PIPE_BYTES: usize = 64 << 10;

impl Pipe {
    fn push(&self, data: &[u8]) -> usize {
        let mut g = self.bytes.lock().unwrap_or_else(|e| e.into_inner());
        let n = data.len().min(PIPE_BYTES.saturating_sub(g.0.len()));
        g.0.extend(&data[..n]);
        self.ready.notify_all();
        n
    }

    fn pop(&self, buf: &mut [u8], wait: Duration) -> io::Result<usize> {
        let g = self.bytes.lock().unwrap_or_else(|e| e.into_inner());
        let (mut g, _) = self
            .ready
            .wait_timeout_while(g, wait, |(q, closed)| q.is_empty() && !*closed)
            .unwrap_or_else(|e| e.into_inner());
        if g.0.is_empty() && g.1 {
            return Err(io::Error::new(io::ErrorKind::BrokenPipe, "the link closed"));
        }
        let n = buf.len().min(g.0.len());
        for (b, x) in buf.iter_mut().zip(g.0.drain(..n)) {
            *b = x;
        }
        Ok(n)
    }

    fn close(&self) {
        self.bytes.lock().unwrap_or_else(|e| e.into_inner()).1 = true;
        self.ready.notify_all();
    }
}

/// The host's end of an in-process link ([`memory_link`]).
#[derive(Debug)]
pub struct MemoryLink {
    name: String,
    to_robot: Arc<Pipe>,
    to_host: Arc<Pipe>,
}

/// The robot's end of an in-process link ([`memory_link`]).
#[derive(Debug)]
pub struct MemoryEndpoint {
    name: String,
    to_robot: Arc<Pipe>,
    to_host: Arc<Pipe>,
}

/// An in-process link named `name`: the host's end for [`crate::Robot`], the robot's for an
/// emulator to serve. Dropping either end closes the link for the other.
pub fn memory_link(name: &str) -> (MemoryLink, MemoryEndpoint) {
    let (to_robot, to_host) = (Arc::new(Pipe::default()), Arc::new(Pipe::default()));
    (
        MemoryLink {
            name: name.into(),
            to_robot: to_robot.clone(),
            to_host: to_host.clone(),
        },
        MemoryEndpoint {
            name: name.into(),
            to_robot,
            to_host,
        },
    )
}

impl Write for MemoryLink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut done = 0;
        while done < buf.len() {
            let n = self.to_robot.push(&buf[done..]);
            if n == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
            done += n;
        }
        Ok(done)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// A [`MemoryLink`]'s reading handle.
#[derive(Debug)]
struct MemoryReader(Arc<Pipe>);

impl Read for MemoryReader {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0.pop(buf, READ_WAIT)
    }
}

impl Link for MemoryLink {
    fn name(&self) -> &str {
        &self.name
    }
    fn reader(&mut self) -> io::Result<Box<dyn Read + Send>> {
        Ok(Box::new(MemoryReader(self.to_host.clone())))
    }
}

impl Drop for MemoryLink {
    fn drop(&mut self) {
        self.to_robot.close();
    }
}

impl Endpoint for MemoryEndpoint {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn read_available(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self.to_robot.pop(buf, Duration::ZERO) {
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(0),
            r => r,
        }
    }
    fn write_some(&mut self, data: &[u8]) -> io::Result<usize> {
        Ok(self.to_host.push(data))
    }
}

impl Drop for MemoryEndpoint {
    fn drop(&mut self) {
        self.to_host.close();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_memory_link_carries_bytes_both_ways_and_closes() {
        let (mut host, mut robot) = memory_link("mem");
        let mut reader = host.reader().unwrap();
        host.write_all(b"kbalance\n").unwrap();
        let mut buf = [0u8; 64];
        let n = robot.read_available(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"kbalance\n");
        assert_eq!(robot.read_available(&mut buf).unwrap(), 0);
        assert_eq!(robot.write_some(b"k\n").unwrap(), 2);
        let n = reader.read(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"k\n");
        // Nothing there: the read waits READ_WAIT and returns none.
        assert_eq!(reader.read(&mut buf).unwrap(), 0);
        drop(robot);
        assert_eq!(
            reader.read(&mut buf).unwrap_err().kind(),
            io::ErrorKind::BrokenPipe
        );
    }
}
