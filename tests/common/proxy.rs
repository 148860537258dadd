//! A proxy in front of a controller (`autocbct carm-sim`) that plays a controller gone wrong:
//! each line the console sends is passed on, answered by the proxy itself, or passed on with
//! the controller's acknowledgement held back for a while. What the controller sends goes
//! through as it is, a whole line at a time, or rewritten ([`start_rewriting`]).

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the proxy does with a line from the console.
pub enum Rule {
    /// Passes it on.
    Forward,
    /// Answers it with this reply instead.
    Answer(serde_json::Value),
    /// Passes it on, and holds the controller's acknowledgement of it this long.
    DelayAck(Duration),
}

/// Starts a proxy to `upstream` that applies `rule` to each request; its address.
pub fn start(upstream: &str, rule: fn(&serde_json::Value) -> Rule) -> String {
    start_rewriting(upstream, rule, |line| line.to_owned()).0
}

/// [`start`], with each line the controller sends rewritten by `rewrite`; its address, and
/// whether the console has closed its side of a connection.
pub fn start_rewriting(
    upstream: &str,
    rule: fn(&serde_json::Value) -> Rule,
    rewrite: fn(&str) -> String,
) -> (String, Arc<AtomicBool>) {
    let closed = Arc::new(AtomicBool::new(false));
    let console_closed = closed.clone();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let upstream = upstream.to_owned();
    std::thread::Builder::new()
        .name("controller-proxy".into())
        .spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { break };
                let Ok(server) = TcpStream::connect(&upstream) else {
                    continue;
                };
                serve(client, server, rule, rewrite, console_closed.clone());
            }
        })
        .unwrap();
    (addr, closed)
}

fn serve(
    client: TcpStream,
    server: TcpStream,
    rule: fn(&serde_json::Value) -> Rule,
    rewrite: fn(&str) -> String,
    closed: Arc<AtomicBool>,
) {
    // One writer to the client at a time, a whole line each.
    let to_client = Arc::new(Mutex::new(client.try_clone().unwrap()));
    let delayed: Arc<Mutex<HashMap<u64, Duration>>> = Arc::default();
    let from_server = BufReader::new(server.try_clone().unwrap());
    let (writer, held) = (to_client.clone(), delayed.clone());
    std::thread::spawn(move || {
        for line in from_server.lines() {
            let Ok(line) = line else { break };
            let line = rewrite(&line);
            let msg: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
            let hold = msg["id"]
                .as_u64()
                .filter(|_| msg["type"] == "ack")
                .and_then(|id| held.lock().unwrap().remove(&id));
            if let Some(hold) = hold {
                let writer = writer.clone();
                std::thread::spawn(move || {
                    std::thread::sleep(hold);
                    writeln!(writer.lock().unwrap(), "{line}").ok();
                });
            } else if writeln!(writer.lock().unwrap(), "{line}").is_err() {
                break;
            }
        }
    });
    let mut to_server = server;
    std::thread::spawn(move || {
        // The loop ends when the console closes its side, unless the controller's did first.
        let mut by_the_console = true;
        for line in BufReader::new(client).lines() {
            let Ok(line) = line else { break };
            let msg: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
            let sent = match rule(&msg) {
                Rule::Forward => writeln!(to_server, "{line}"),
                Rule::Answer(reply) => writeln!(to_client.lock().unwrap(), "{reply}"),
                Rule::DelayAck(hold) => {
                    if let Some(id) = msg["id"].as_u64() {
                        delayed.lock().unwrap().insert(id, hold);
                    }
                    writeln!(to_server, "{line}")
                }
            };
            if sent.is_err() {
                by_the_console = false;
                break;
            }
        }
        if by_the_console {
            closed.store(true, Ordering::Relaxed);
        }
    });
}
