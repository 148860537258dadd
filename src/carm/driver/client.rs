//! The client of an external C-arm controller over the link protocol ([`super::wire`]).
//!
//! A reader thread keeps the newest state and answers pending requests; a heartbeat thread feeds
//! the controller's watchdog. When the connection closes, or no state arrives for
//! [`LINK_TIMEOUT_S`] (lines that are not states do not count), the link is reported lost in the
//! state's `fault`, every further command is refused, and the connection is shut down.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read as _, Write as _};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::wire::{self, HEARTBEAT_S, LINK_TIMEOUT_S, Reply, Request, VERSION};
use super::{CArmDriver, CArmState, DriverError, JointLimit, MoveRequest, TrajectoryRequest};

struct Shared {
    state: CArmState,
    last_state_at: Instant,
    lost: Option<String>,
    /// A state came from the controller (its positions are its own, not the zeros before).
    stated: bool,
    pending: HashMap<u64, SyncSender<Reply>>,
    subscribers: Vec<SyncSender<CArmState>>,
    /// The connection, shut down when the link is lost: the controller sees it close (and
    /// stops a motion at once, not after its watchdog), and nothing more is read or written.
    socket: Option<TcpStream>,
}

impl Shared {
    fn publish(&mut self) {
        let s = self.state.clone();
        self.subscribers.retain(|tx| {
            !matches!(
                tx.try_send(s.clone()),
                Err(std::sync::mpsc::TrySendError::Disconnected(_))
            )
        });
    }

    fn lose(&mut self, why: String) {
        if self.lost.is_none() {
            log::error!("{why}");
            self.lost = Some(why.clone());
            self.state.fault = Some(why);
            self.state.moving = false;
            self.pending.clear();
            self.publish();
            if let Some(socket) = &self.socket
                && let Err(e) = socket.shutdown(std::net::Shutdown::Both)
            {
                log::warn!("controller link: the lost connection could not be shut down: {e}");
            }
        }
    }
}

/// A connection to an external controller.
pub struct TcpLink {
    addr: SocketAddr,
    limits: Vec<JointLimit>,
    shared: Arc<Mutex<Shared>>,
    writer: Arc<Mutex<TcpStream>>,
    next_id: AtomicU64,
    closing: Arc<AtomicBool>,
}

fn write_line(w: &Mutex<TcpStream>, req: &Request) -> Result<(), DriverError> {
    let mut s = w
        .lock()
        .map_err(|_| DriverError::Link("writer lock poisoned".into()))?;
    s.write_all(wire::line(req).as_bytes())
        .map_err(|e| DriverError::Link(format!("link lost: {e}")))
}

fn read_reply(
    reader: &mut BufReader<TcpStream>,
    id: u64,
    deadline: Instant,
) -> Result<Reply, DriverError> {
    let mut line = String::new();
    loop {
        if Instant::now() > deadline {
            return Err(DriverError::Link(
                "the controller did not answer in time".into(),
            ));
        }
        // A read that times out keeps what it read of the line: the rest follows.
        match reader.read_line(&mut line) {
            Ok(0) => {
                return Err(DriverError::Link(
                    "the controller closed the connection".into(),
                ));
            }
            Ok(_) if !line.ends_with('\n') && line.len() < wire::MAX_LINE => continue,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) => return Err(DriverError::Link(e.to_string())),
        }
        let parsed = serde_json::from_str::<Reply>(line.trim());
        line.clear();
        let Ok(reply) = parsed else {
            continue;
        };
        match &reply {
            Reply::Ack { id: i, .. } | Reply::Describe { id: i, .. } if *i == id => {
                return Ok(reply);
            }
            Reply::Error { id: Some(i), .. } if *i == id => return Ok(reply),
            _ => {}
        }
    }
}

impl TcpLink {
    /// Connects, authenticates with `token`, and reads the joints.
    pub fn connect(addr: &str, token: &str, timeout: Duration) -> Result<Self, DriverError> {
        let sock = addr
            .to_socket_addrs()
            .map_err(|e| DriverError::Link(format!("{addr}: {e}")))?
            .next()
            .ok_or_else(|| DriverError::Link(format!("{addr}: no address")))?;
        let stream = TcpStream::connect_timeout(&sock, timeout)
            .map_err(|e| DriverError::Link(format!("cannot connect to {sock}: {e}")))?;
        stream.set_nodelay(true).ok();
        stream
            .set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(|e| DriverError::Link(e.to_string()))?;
        let writer = Arc::new(Mutex::new(
            stream
                .try_clone()
                .map_err(|e| DriverError::Link(e.to_string()))?,
        ));
        let mut reader = BufReader::new(stream);
        let deadline = Instant::now() + timeout;
        write_line(
            &writer,
            &Request::Hello {
                v: VERSION,
                id: 1,
                token: token.to_owned(),
                client: format!("autocbct {}", env!("CARGO_PKG_VERSION")),
            },
        )?;
        match read_reply(&mut reader, 1, deadline)? {
            Reply::Ack { .. } => {}
            Reply::Error { code, message, .. } => {
                return Err(DriverError::Controller { code, message });
            }
            _ => return Err(DriverError::Link("unexpected answer to hello".into())),
        }
        write_line(&writer, &Request::Describe { v: VERSION, id: 2 })?;
        let limits = match read_reply(&mut reader, 2, deadline)? {
            Reply::Describe { joints, .. } => joints,
            Reply::Error { code, message, .. } => {
                return Err(DriverError::Controller { code, message });
            }
            _ => return Err(DriverError::Link("unexpected answer to describe".into())),
        };
        let shared = Arc::new(Mutex::new(Shared {
            state: CArmState {
                positions: vec![0.0; limits.len()],
                ..Default::default()
            },
            last_state_at: Instant::now(),
            lost: None,
            stated: false,
            pending: HashMap::new(),
            subscribers: Vec::new(),
            socket: reader.get_ref().try_clone().ok(),
        }));
        let closing = Arc::new(AtomicBool::new(false));
        let link = Self {
            addr: sock,
            limits,
            shared,
            writer,
            next_id: AtomicU64::new(3),
            closing,
        };
        link.spawn_reader(reader)?;
        link.spawn_heartbeat()?;
        link.wait_for_a_state(deadline)?;
        Ok(link)
    }

    /// Waits until the controller has sent its state: before, the link knows not where the
    /// C-arm stands, and no motion could be checked from there.
    fn wait_for_a_state(&self, deadline: Instant) -> Result<(), DriverError> {
        loop {
            if let Ok(s) = self.shared.lock() {
                if let Some(l) = &s.lost {
                    return Err(DriverError::Link(l.clone()));
                }
                if s.stated {
                    return Ok(());
                }
            }
            if Instant::now() > deadline {
                return Err(DriverError::Link(
                    "the controller sent no state after the hello: where the C-arm stands is not known".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn spawn_reader(&self, mut reader: BufReader<TcpStream>) -> Result<(), DriverError> {
        let (shared, closing, names) = (
            self.shared.clone(),
            self.closing.clone(),
            self.limits
                .iter()
                .map(|l| l.name.clone())
                .collect::<Vec<_>>(),
        );
        std::thread::Builder::new()
            .name("carm-link-rx".into())
            .spawn(move || {
                let mut line = String::new();
                while !closing.load(Ordering::Relaxed) {
                    // A read that times out keeps what it read of the line: the rest follows.
                    // Never more than one byte past the longest line (a stream without a
                    // newline does not grow the line without end).
                    let room = (wire::MAX_LINE + 1).saturating_sub(line.len()).max(1) as u64;
                    let r = (&mut reader).take(room).read_line(&mut line);
                    let Ok(mut s) = shared.lock() else { return };
                    // A link closed as lost keeps its fault: what the controller says after
                    // that is not believed.
                    if s.lost.is_some() {
                        return;
                    }
                    // Checked on every pass: lines that are not states (garbled, or not
                    // understood) do not keep a link alive.
                    if s.last_state_at.elapsed().as_secs_f64() > LINK_TIMEOUT_S {
                        s.lose(format!(
                            "link lost: no state from the controller for {LINK_TIMEOUT_S:.1} s"
                        ));
                        return;
                    }
                    if line.len() > wire::MAX_LINE {
                        s.lose(format!(
                            "link lost: the controller sent a line longer than {} bytes",
                            wire::MAX_LINE
                        ));
                        return;
                    }
                    match r {
                        Ok(0) => {
                            s.lose("link lost: the controller closed the connection".into());
                            return;
                        }
                        Ok(_) if !line.ends_with('\n') => continue,
                        Ok(_) => {}
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) =>
                        {
                            continue;
                        }
                        Err(e) => {
                            s.lose(format!("link lost: {e}"));
                            return;
                        }
                    }
                    let parsed = serde_json::from_str::<Reply>(line.trim());
                    line.clear();
                    let Ok(reply) = parsed else { continue };
                    // Only a state keeps the link alive: a controller that answers the
                    // heartbeats but says nothing of where the C-arm stands is not watched.
                    if matches!(reply, Reply::State { .. }) {
                        s.last_state_at = Instant::now();
                    }
                    match reply {
                        Reply::State {
                            seq,
                            t_s,
                            joints,
                            moving,
                            move_id,
                            arrived,
                            fault,
                            ..
                        } => {
                            s.state = CArmState {
                                seq,
                                t_s,
                                positions: names
                                    .iter()
                                    .map(|n| joints.get(n).copied().unwrap_or(f64::NAN))
                                    .collect(),
                                moving,
                                move_id,
                                arrived,
                                fault,
                            };
                            s.stated = true;
                            s.publish();
                        }
                        Reply::Ack { id, .. }
                        | Reply::Describe { id, .. }
                        | Reply::Error { id: Some(id), .. } => {
                            if let Some(tx) = s.pending.remove(&id) {
                                tx.try_send(reply).ok();
                            }
                        }
                        Reply::Error {
                            id: None,
                            code,
                            message,
                            ..
                        } => log::warn!("controller: {code}: {message}"),
                    }
                }
            })
            .map(|_| ())
            .map_err(|e| DriverError::Link(e.to_string()))
    }

    fn spawn_heartbeat(&self) -> Result<(), DriverError> {
        let (writer, closing, shared) = (
            self.writer.clone(),
            self.closing.clone(),
            self.shared.clone(),
        );
        std::thread::Builder::new()
            .name("carm-link-heartbeat".into())
            .spawn(move || {
                let mut id = u64::MAX / 2;
                while !closing.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_secs_f64(HEARTBEAT_S));
                    if shared.lock().map(|s| s.lost.is_some()).unwrap_or(true) {
                        return;
                    }
                    id += 1;
                    if write_line(&writer, &Request::Heartbeat { v: VERSION, id }).is_err() {
                        return;
                    }
                }
            })
            .map(|_| ())
            .map_err(|e| DriverError::Link(e.to_string()))
    }

    fn request(&self, make: impl FnOnce(u64) -> Request) -> Result<Reply, DriverError> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = sync_channel(1);
        {
            let mut s = self
                .shared
                .lock()
                .map_err(|_| DriverError::Link("link state poisoned".into()))?;
            if let Some(l) = &s.lost {
                return Err(DriverError::Link(l.clone()));
            }
            s.pending.insert(id, tx);
        }
        if let Err(e) = write_line(&self.writer, &make(id)) {
            if let (Ok(mut s), DriverError::Link(why)) = (self.shared.lock(), &e) {
                s.pending.remove(&id);
                s.lose(why.clone());
            }
            return Err(e);
        }
        match rx.recv_timeout(ANSWER_TIMEOUT) {
            Ok(Reply::Error { code, message, .. }) => {
                Err(DriverError::Controller { code, message })
            }
            Ok(r) => Ok(r),
            Err(_) => {
                let lost = self.shared.lock().ok().and_then(|mut s| {
                    // An answer that comes later has no one to go to.
                    s.pending.remove(&id);
                    s.lost.clone()
                });
                Err(DriverError::Link(lost.unwrap_or_else(|| {
                    format!(
                        "the controller did not answer within {} s",
                        ANSWER_TIMEOUT.as_secs()
                    )
                })))
            }
        }
    }

    /// A motion command: its move id once the controller acknowledged it. When the controller
    /// did not answer in time, or acknowledged without a move id, the motion may be running
    /// (an answer late or garbled) with nothing to follow it: a stop is sent and the link is
    /// closed as lost, so that the console neither moves the C-arm further nor believes it at
    /// rest. (An error answer is a refusal: nothing moves.)
    fn motion_request(&self, make: impl FnOnce(u64) -> Request) -> Result<u64, DriverError> {
        let failed = |why: String| {
            let id = self.next_id.fetch_add(1, Ordering::Relaxed);
            let stop = match write_line(&self.writer, &Request::Stop { v: VERSION, id }) {
                Ok(()) => "a stop was sent",
                Err(_) => "the stop could not be sent either",
            };
            let why = format!(
                "link lost: {why}; the motion may have started, so {stop} and the link is closed. Check the C-arm, then connect again"
            );
            if let Ok(mut s) = self.shared.lock() {
                s.lose(why.clone());
            }
            DriverError::Link(why)
        };
        match self.request(make) {
            Ok(Reply::Ack {
                move_id: Some(m), ..
            }) => Ok(m),
            Ok(_) => Err(failed(
                "the controller acknowledged the motion without a move id".into(),
            )),
            Err(DriverError::Link(why)) if !why.starts_with("link lost") => Err(failed(why)),
            Err(e) => Err(e),
        }
    }
}

/// How long a request waits for the controller's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

impl Drop for TcpLink {
    /// A link dropped while the C-arm moves sends `stop` first (without waiting for the reply):
    /// the console that watched the motion is going. The server also stops a motion whose
    /// commanding connection closes; this covers controllers that do not.
    fn drop(&mut self) {
        let moving = self
            .shared
            .lock()
            .is_ok_and(|s| s.lost.is_none() && s.state.moving);
        if moving {
            let id = self.next_id.fetch_add(1, Ordering::Relaxed);
            if let Err(e) = write_line(&self.writer, &Request::Stop { v: VERSION, id }) {
                log::warn!("controller link: the closing stop could not be sent: {e}");
            }
        }
        self.closing.store(true, Ordering::Relaxed);
        if let Ok(s) = self.writer.lock() {
            s.shutdown(std::net::Shutdown::Both).ok();
        }
    }
}

impl CArmDriver for TcpLink {
    fn describe(&self) -> String {
        format!("controller at {}", self.addr)
    }

    fn joints(&self) -> &[JointLimit] {
        &self.limits
    }

    fn state(&self) -> CArmState {
        self.shared
            .lock()
            .map(|s| s.state.clone())
            .unwrap_or_default()
    }

    fn move_to(&mut self, req: &MoveRequest) -> Result<u64, DriverError> {
        let targets = req.targets.iter().cloned().collect();
        self.motion_request(|id| Request::Move {
            v: VERSION,
            id,
            targets,
        })
    }

    fn run_trajectory(&mut self, req: &TrajectoryRequest) -> Result<u64, DriverError> {
        let waypoints = req
            .waypoints
            .iter()
            .map(|w| w.iter().cloned().collect())
            .collect();
        let times_s = req.times_s.clone();
        self.motion_request(|id| Request::Trajectory {
            v: VERSION,
            id,
            times_s,
            waypoints,
        })
    }

    fn stop(&mut self) -> Result<(), DriverError> {
        self.request(|id| Request::Stop { v: VERSION, id })
            .map(|_| ())
    }

    fn subscribe(&mut self) -> Receiver<CArmState> {
        let (tx, rx) = sync_channel(64);
        if let Ok(mut s) = self.shared.lock() {
            s.subscribers.push(tx);
        }
        rx
    }
}
