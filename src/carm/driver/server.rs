//! Serves the controller link protocol from the simulator (`autocbct carm-sim`).
//!
//! Each connection gets a reader thread and a state thread (20 Hz); writes share one lock so lines
//! never interleave. The first message must be `hello` with the shared token; a wrong token is
//! refused and the connection closed. Every line that cannot be read or obeyed gets an `error`
//! reply and the server goes on serving. A watchdog stops the motion when an authenticated client
//! is silent for [`WATCHDOG_S`] while something moves, and a motion a client commanded is stopped
//! the moment that client's connection closes: nothing watches its way any more.

use std::io::{BufRead, BufReader, Read as _, Write as _};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::sim::SimDriver;
use super::wire::{self, MAX_LINE, Reply, Request, VERSION, WATCHDOG_S};
use super::{CArmDriver, DriverError, MoveRequest, TrajectoryRequest};

/// Serves connections on `listener` until `shutdown` is set.
pub fn serve(
    listener: TcpListener,
    driver: Arc<Mutex<SimDriver>>,
    token: String,
    shutdown: Arc<AtomicBool>,
) -> std::io::Result<()> {
    listener.set_nonblocking(true)?;
    let token = Arc::new(token);
    while !shutdown.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                log::info!("controller link: connection from {peer}");
                let (driver, token, shutdown) = (driver.clone(), token.clone(), shutdown.clone());
                std::thread::Builder::new()
                    .name(format!("carm-link-{peer}"))
                    .spawn(move || {
                        if let Err(e) = connection(stream, driver, &token, shutdown) {
                            log::info!("controller link {peer}: {e}");
                        }
                    })?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

fn send(w: &Mutex<TcpStream>, reply: &Reply) -> std::io::Result<()> {
    let mut s = w
        .lock()
        .map_err(|_| std::io::Error::other("writer lock poisoned"))?;
    s.write_all(wire::line(reply).as_bytes())
}

fn state_reply(driver: &Mutex<SimDriver>) -> Option<Reply> {
    let d = driver.lock().ok()?;
    let s = d.state();
    let joints = d
        .joints()
        .iter()
        .zip(&s.positions)
        .map(|(l, v)| (l.name.clone(), *v))
        .collect();
    Some(Reply::State {
        v: VERSION,
        seq: s.seq,
        t_s: s.t_s,
        joints,
        moving: s.moving,
        move_id: s.move_id,
        arrived: s.arrived,
        fault: s.fault,
    })
}

fn connection(
    stream: TcpStream,
    driver: Arc<Mutex<SimDriver>>,
    token: &str,
    shutdown: Arc<AtomicBool>,
) -> std::io::Result<()> {
    stream.set_nodelay(true).ok();
    stream.set_read_timeout(Some(Duration::from_millis(100)))?;
    let writer = Arc::new(Mutex::new(stream.try_clone()?));
    let closed = Arc::new(AtomicBool::new(false));
    let authed = Arc::new(AtomicBool::new(false));
    {
        let (writer, driver, closed, authed, shutdown) = (
            writer.clone(),
            driver.clone(),
            closed.clone(),
            authed.clone(),
            shutdown.clone(),
        );
        std::thread::Builder::new()
            .name("carm-link-state".into())
            .spawn(move || {
                while !closed.load(Ordering::Relaxed) && !shutdown.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(50));
                    if !authed.load(Ordering::Relaxed) {
                        continue;
                    }
                    let Some(r) = state_reply(&driver) else { break };
                    if send(&writer, &r).is_err() {
                        break;
                    }
                }
            })?;
    }
    let mut reader = BufReader::new(stream);
    let mut buf = Vec::new();
    let mut last_heard = Instant::now();
    // The last motion this connection commanded, stopped if it still runs when the link closes.
    let mut commanded: Option<u64> = None;
    let result = loop {
        if shutdown.load(Ordering::Relaxed) {
            break Ok(());
        }
        buf.clear();
        let n = match (&mut reader)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut buf)
        {
            Ok(0) => break Ok(()),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if authed.load(Ordering::Relaxed) && last_heard.elapsed().as_secs_f64() > WATCHDOG_S
                {
                    if let Ok(d) = driver.lock()
                        && d.state().moving
                    {
                        d.stop_because("watchdog: no heartbeat from the console; motion stopped");
                        log::warn!("controller link: watchdog stopped the motion");
                    }
                    last_heard = Instant::now();
                }
                continue;
            }
            Err(e) => break Err(e),
        };
        last_heard = Instant::now();
        if n > MAX_LINE && !buf.ends_with(b"\n") {
            send(
                &writer,
                &wire::error(
                    None,
                    "too_long",
                    format!("a line is longer than {MAX_LINE} bytes"),
                ),
            )?;
            // Skip the rest of the long line.
            let mut rest = Vec::new();
            reader.read_until(b'\n', &mut rest).ok();
            continue;
        }
        let text = String::from_utf8_lossy(&buf);
        let text = text.trim();
        if text.is_empty() {
            continue;
        }
        let req: Request = match serde_json::from_str(text) {
            Ok(r) => r,
            Err(e) => {
                let id = serde_json::from_str::<serde_json::Value>(text)
                    .ok()
                    .and_then(|v| v.get("id").and_then(|i| i.as_u64()));
                let code =
                    if id.is_some() || serde_json::from_str::<serde_json::Value>(text).is_ok() {
                        "bad_message"
                    } else {
                        "bad_json"
                    };
                send(&writer, &wire::error(id, code, e.to_string()))?;
                continue;
            }
        };
        let id = req.id();
        if req.version() != VERSION {
            send(
                &writer,
                &wire::error(
                    Some(id),
                    "version",
                    format!("this controller speaks version {VERSION}"),
                ),
            )?;
            continue;
        }
        if !authed.load(Ordering::Relaxed) {
            match &req {
                Request::Hello {
                    token: t, client, ..
                } if t == token => {
                    authed.store(true, Ordering::Relaxed);
                    log::info!("controller link: {client} authenticated");
                    send(
                        &writer,
                        &Reply::Ack {
                            v: VERSION,
                            id,
                            move_id: None,
                        },
                    )?;
                }
                Request::Hello { .. } => {
                    send(
                        &writer,
                        &wire::error(Some(id), "unauthorized", "wrong token"),
                    )?;
                    break Ok(());
                }
                _ => send(
                    &writer,
                    &wire::error(Some(id), "unauthorized", "send hello with the token first"),
                )?,
            }
            continue;
        }
        let reply = handle(&driver, req);
        if let Reply::Ack {
            move_id: Some(m), ..
        } = &reply
        {
            commanded = Some(*m);
        }
        if let Err(e) = send(&writer, &reply) {
            break Err(e);
        }
    };
    closed.store(true, Ordering::Relaxed);
    if let Some(m) = commanded
        && let Ok(d) = driver.lock()
    {
        let s = d.state();
        if s.moving && s.move_id == Some(m) {
            d.stop_because(
                "link closed: the console that commanded the motion is gone; motion stopped",
            );
            log::warn!("controller link: the commanding connection closed; motion {m} stopped");
        }
    }
    result
}

fn refusal(id: u64, e: DriverError) -> Reply {
    let code = match &e {
        DriverError::Limit { .. } => "limit",
        DriverError::UnknownJoint(_) => "unknown_joint",
        DriverError::BadRequest(_) => "bad_request",
        DriverError::Collision(_) => "collision",
        DriverError::Link(_) | DriverError::Controller { .. } => "internal",
    };
    wire::error(Some(id), code, e.to_string())
}

fn handle(driver: &Mutex<SimDriver>, req: Request) -> Reply {
    let Ok(mut d) = driver.lock() else {
        return wire::error(Some(req.id()), "internal", "the simulator failed");
    };
    match req {
        Request::Hello { id, .. } | Request::Heartbeat { id, .. } => Reply::Ack {
            v: VERSION,
            id,
            move_id: None,
        },
        Request::Describe { id, .. } => Reply::Describe {
            v: VERSION,
            id,
            joints: d.joints().to_vec(),
        },
        Request::Move { id, targets, .. } => {
            let req = MoveRequest {
                targets: targets.into_iter().collect(),
                override_collision: false,
                accepted_m: Vec::new(),
            };
            match d.move_to(&req) {
                Ok(m) => Reply::Ack {
                    v: VERSION,
                    id,
                    move_id: Some(m),
                },
                Err(e) => refusal(id, e),
            }
        }
        Request::Trajectory {
            id,
            times_s,
            waypoints,
            ..
        } => {
            let req = TrajectoryRequest {
                times_s,
                waypoints: waypoints
                    .into_iter()
                    .map(|w| w.into_iter().collect())
                    .collect(),
                override_collision: false,
                accepted_m: Vec::new(),
            };
            match d.run_trajectory(&req) {
                Ok(m) => Reply::Ack {
                    v: VERSION,
                    id,
                    move_id: Some(m),
                },
                Err(e) => refusal(id, e),
            }
        }
        Request::Stop { id, .. } => match d.stop() {
            Ok(()) => Reply::Ack {
                v: VERSION,
                id,
                move_id: None,
            },
            Err(e) => refusal(id, e),
        },
    }
}
