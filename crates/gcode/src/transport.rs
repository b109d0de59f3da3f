//! Byte transports and the threads that run [`SimMarlin`] behind them.
//!
//! The driver needs only [`Transport`]: `Read + Write + Send`, where a read returns within a
//! bounded time (`Err(TimedOut | WouldBlock)` when nothing arrived, `Ok(0)` when the peer is
//! gone). [`MemoryPort`] is an in-process duplex pipe with that behaviour; a real serial port or
//! a pseudo-terminal comes from [`open_serial`].

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::sim::{SimConfig, SimMarlin};

/// What the driver talks through.
pub trait Transport: Read + Write + Send + 'static {}
impl<T: Read + Write + Send + 'static> Transport for T {}

#[derive(Debug, Default)]
struct Pipe {
    bytes: Mutex<(VecDeque<u8>, bool)>,
    ready: Condvar,
}

/// One end of an in-memory duplex byte pipe.
#[derive(Debug)]
pub struct MemoryPort {
    incoming: Arc<Pipe>,
    outgoing: Arc<Pipe>,
    read_timeout: Duration,
}

impl MemoryPort {
    /// Two connected ends; reads wait at most `read_timeout`.
    pub fn pair(read_timeout: Duration) -> (MemoryPort, MemoryPort) {
        let a = Arc::new(Pipe::default());
        let b = Arc::new(Pipe::default());
        (
            MemoryPort {
                incoming: a.clone(),
                outgoing: b.clone(),
                read_timeout,
            },
            MemoryPort {
                incoming: b,
                outgoing: a,
                read_timeout,
            },
        )
    }

    /// Bytes waiting to be read.
    pub fn available(&self) -> usize {
        self.incoming.bytes.lock().map(|g| g.0.len()).unwrap_or(0)
    }
}

impl Drop for MemoryPort {
    fn drop(&mut self) {
        for p in [&self.incoming, &self.outgoing] {
            if let Ok(mut g) = p.bytes.lock() {
                g.1 = true;
            }
            p.ready.notify_all();
        }
    }
}

impl Read for MemoryPort {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let deadline = Instant::now() + self.read_timeout;
        let mut g = self
            .incoming
            .bytes
            .lock()
            .map_err(|_| io::Error::other("pipe poisoned"))?;
        loop {
            if !g.0.is_empty() {
                let n = buf.len().min(g.0.len());
                for (dst, src) in buf.iter_mut().zip(g.0.drain(..n)) {
                    *dst = src;
                }
                return Ok(n);
            }
            if g.1 {
                return Ok(0);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(io::Error::new(io::ErrorKind::TimedOut, "no data"));
            }
            g = self
                .incoming
                .ready
                .wait_timeout(g, deadline - now)
                .map_err(|_| io::Error::other("pipe poisoned"))?
                .0;
        }
    }
}

impl Write for MemoryPort {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut g = self
            .outgoing
            .bytes
            .lock()
            .map_err(|_| io::Error::other("pipe poisoned"))?;
        if g.1 {
            return Err(io::Error::new(io::ErrorKind::BrokenPipe, "peer closed"));
        }
        g.0.extend(buf);
        self.outgoing.ready.notify_all();
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Opens a serial device (or the slave side of a pseudo-terminal) for the driver.
pub fn open_serial(
    path: &str,
    baud_rate: u32,
    read_timeout: Duration,
) -> Result<serialport::TTYPort, serialport::Error> {
    serialport::new(path, baud_rate)
        .timeout(read_timeout)
        .open_native()
}

/// A simulated board running on its own thread.
#[derive(Debug)]
pub struct SimHandle {
    sim: Arc<Mutex<SimMarlin>>,
    stop: Arc<AtomicBool>,
    disconnect: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SimHandle {
    /// Runs `f` on the simulator state (log, positions).
    pub fn with<R>(&self, f: impl FnOnce(&SimMarlin) -> R) -> R {
        let g = self.sim.lock().unwrap_or_else(|e| e.into_inner());
        f(&g)
    }

    /// Runs `f` with mutable access (e.g. to place the board before connecting).
    pub fn with_mut<R>(&self, f: impl FnOnce(&mut SimMarlin) -> R) -> R {
        let mut g = self.sim.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut g)
    }

    /// Drops the connection now (the host sees end of file / an I/O error).
    pub fn disconnect(&self) {
        self.disconnect.store(true, Ordering::SeqCst);
    }

    /// Stops the thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn run_sim<P: Read + Write>(
    mut port: P,
    sim: Arc<Mutex<SimMarlin>>,
    stop: Arc<AtomicBool>,
    disconnect: Arc<AtomicBool>,
    speedup: f64,
) {
    let start = Instant::now();
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::SeqCst) {
        let free = {
            let g = sim.lock().unwrap_or_else(|e| e.into_inner());
            if g.wants_disconnect() {
                break;
            }
            g.rx_free()
        };
        if disconnect.load(Ordering::SeqCst) {
            break;
        }
        // Flow control: read no more than the firmware's RX buffer can take.
        let want = free.min(buf.len());
        let got = if want > 0 {
            match port.read(&mut buf[..want]) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    0
                }
                // A pty with no client connected reports EIO: keep serving.
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(2));
                    0
                }
            }
        } else {
            std::thread::sleep(Duration::from_micros(200));
            0
        };
        let out = {
            let mut g = sim.lock().unwrap_or_else(|e| e.into_inner());
            if got > 0 {
                g.receive(&buf[..got]);
            }
            let now = start.elapsed().as_secs_f64() * speedup;
            g.advance(now);
            g.take_output()
        };
        if !out.is_empty() && port.write_all(&out).is_err() {
            // No client right now (pty): the output is lost, as on a real USB port.
        }
    }
}

/// Starts `SimMarlin` on a thread behind an in-memory port; returns the host's end.
/// Simulated time runs `speedup` times faster than real time.
pub fn spawn_memory_sim(cfg: SimConfig, speedup: f64) -> (MemoryPort, SimHandle) {
    let (host, board) = MemoryPort::pair(Duration::from_millis(1));
    let sim = Arc::new(Mutex::new(SimMarlin::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let disconnect = Arc::new(AtomicBool::new(false));
    let thread = {
        let (sim, stop, disconnect) = (sim.clone(), stop.clone(), disconnect.clone());
        std::thread::Builder::new()
            .name("sim-marlin".into())
            .spawn(move || run_sim(board, sim, stop, disconnect, speedup))
            .expect("spawn sim thread")
    };
    (
        host,
        SimHandle {
            sim,
            stop,
            disconnect,
            thread: Some(thread),
        },
    )
}

/// Starts `SimMarlin` on a pseudo-terminal; returns the device path a host opens and the handle.
///
/// `TTYPort::pair` is not thread-safe: callers that create several ptys concurrently (tests)
/// must serialise the calls.
pub fn spawn_pty_sim(
    cfg: SimConfig,
    speedup: f64,
) -> Result<(String, SimHandle), serialport::Error> {
    use serialport::SerialPort;
    let (mut master, slave) = serialport::TTYPort::pair()?;
    master.set_timeout(Duration::from_millis(1))?;
    let path = slave
        .name()
        .ok_or_else(|| serialport::Error::new(serialport::ErrorKind::Unknown, "pty has no name"))?;
    let sim = Arc::new(Mutex::new(SimMarlin::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let disconnect = Arc::new(AtomicBool::new(false));
    let thread = {
        let (sim, stop, disconnect) = (sim.clone(), stop.clone(), disconnect.clone());
        std::thread::Builder::new()
            .name("sim-marlin-pty".into())
            .spawn(move || {
                // Close our slave handle: clients open the device by path (exclusively, as a
                // real port), and while none is connected the master just reports EIO.
                drop(slave);
                run_sim(master, sim, stop, disconnect, speedup);
            })
            .map_err(|e| serialport::Error::new(serialport::ErrorKind::Io(e.kind()), "spawn"))?
    };
    Ok((
        path,
        SimHandle {
            sim,
            stop,
            disconnect,
            thread: Some(thread),
        },
    ))
}
