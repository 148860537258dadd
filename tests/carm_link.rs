//! The controller link end to end: `autocbct carm-sim` in a child process on a loopback port,
//! driven by the TCP client.

use std::io::{BufRead, BufReader, Write as _};
use std::net::TcpStream;
use std::process::Command;
use std::time::{Duration, Instant};

use autocbct::carm::driver::client::TcpLink;
use autocbct::carm::driver::wire::LINK_TIMEOUT_S;
use autocbct::carm::driver::{CArmDriver, MoveRequest};
use common::carm_sim::{Server, start_server, start_server_with};

mod common;

fn wait_for(
    link: &TcpLink,
    timeout: Duration,
    mut cond: impl FnMut(&autocbct::carm::driver::CArmState) -> bool,
) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if cond(&link.state()) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

/// The controller asked directly (a link of its own), once its C-arm is at rest: its state and
/// `joint`'s position; `what` fails the test when it does not come to rest within 5 s.
fn at_rest(server: &Server, joint: &str, what: &str) -> (autocbct::carm::driver::CArmState, f64) {
    let watcher = TcpLink::connect(&server.addr, "tok", Duration::from_secs(5)).expect("connects");
    assert!(
        wait_for(&watcher, Duration::from_secs(5), |st| st.seq > 0
            && !st.moving),
        "{what}"
    );
    let st = watcher.state();
    let p = watcher
        .joints()
        .iter()
        .position(|j| j.name == joint)
        .expect("the joint");
    let at = st.positions[p];
    (st, at)
}

#[test]
fn a_move_streams_states_until_arrival() {
    let server = start_server("s3cret", 10.0);
    let mut link =
        TcpLink::connect(&server.addr, "s3cret", Duration::from_secs(5)).expect("connects");
    let names: Vec<String> = link.joints().iter().map(|j| j.name.clone()).collect();
    assert!(
        names.contains(&"propeller".to_owned()) && names.contains(&"table_height".to_owned()),
        "{names:?}"
    );
    let states = link.subscribe();
    let id = link
        .move_to(&MoveRequest {
            targets: vec![("propeller".into(), 0.5), ("table_height".into(), 0.9)],
            ..Default::default()
        })
        .expect("move accepted");
    let mut seen = 0;
    let start = Instant::now();
    let mut arrived = false;
    while start.elapsed() < Duration::from_secs(20) {
        if let Ok(s) = states.recv_timeout(Duration::from_millis(500)) {
            seen += 1;
            if s.arrived == Some(id) {
                let p = names.iter().position(|n| n == "propeller").unwrap();
                assert!((s.positions[p] - 0.5).abs() < 1e-6);
                arrived = true;
                break;
            }
        }
    }
    assert!(arrived, "no arrival after {seen} states");
    assert!(seen > 3, "only {seen} states before arrival");
}

#[test]
fn killing_the_server_mid_move_is_reported_within_the_timeout() {
    let mut server = start_server("tok", 1.0);
    let mut link = TcpLink::connect(&server.addr, "tok", Duration::from_secs(5)).unwrap();
    link.move_to(&MoveRequest {
        targets: vec![("propeller".into(), 1.5)],
        ..Default::default()
    })
    .unwrap();
    assert!(wait_for(&link, Duration::from_secs(2), |s| s.moving));
    server.child.kill().unwrap();
    let killed = Instant::now();
    let lost = wait_for(&link, Duration::from_secs_f64(LINK_TIMEOUT_S + 1.0), |s| {
        s.fault
            .as_deref()
            .is_some_and(|f| f.starts_with("link lost"))
    });
    let took = killed.elapsed().as_secs_f64();
    assert!(
        lost && took <= LINK_TIMEOUT_S,
        "link loss reported after {took:.2} s (lost = {lost})"
    );
    let err = link
        .move_to(&MoveRequest {
            targets: vec![("propeller".into(), 0.0)],
            ..Default::default()
        })
        .unwrap_err();
    assert!(err.to_string().contains("link lost"), "{err}");
}

#[test]
fn malformed_lines_each_get_an_error_and_the_server_keeps_serving() {
    let server = start_server("tok", 10.0);
    let mut s = TcpStream::connect(&server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut reader = BufReader::new(s.try_clone().unwrap());
    writeln!(
        s,
        r#"{{"type":"hello","v":1,"id":1,"token":"tok","client":"fuzz"}}"#
    )
    .unwrap();
    let mut rng = autocbct::util::rng::Rng::new(99);
    let junk_kinds = [
        "{",
        "null",
        "[]",
        "42",
        "\"text\"",
        r#"{"type":"move"}"#,
        r#"{"type":"fly","v":1,"id":3}"#,
        r#"{"type":"move","v":1,"id":4,"targets":{"warp_drive":1.0}}"#,
        r#"{"type":"move","v":1,"id":5,"targets":{"propeller":99}}"#,
        r#"{"type":"move","v":2,"id":6,"targets":{}}"#,
        r#"{"type":"stop","v":1}"#,
    ];
    let mut sent = 0;
    for i in 0..1000 {
        let line = if i % 3 == 0 {
            // Random bytes (no newline inside).
            (0..rng.below(60) + 1)
                .map(|_| (rng.below(94) as u8 + 33) as char)
                .collect::<String>()
        } else {
            junk_kinds[rng.below(junk_kinds.len())].to_owned()
        };
        writeln!(s, "{line}").unwrap();
        sent += 1;
    }
    // Count replies that are errors; skip state reports and the hello ack.
    let mut errors = 0;
    let mut line = String::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while errors < sent && Instant::now() < deadline {
        line.clear();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: serde_json::Value =
            serde_json::from_str(line.trim()).expect("the server writes JSON");
        if v["type"] == "error" {
            errors += 1;
        }
    }
    assert_eq!(errors, sent, "every malformed line gets one error reply");
    // Still serving: a new client can connect and move.
    let mut link =
        TcpLink::connect(&server.addr, "tok", Duration::from_secs(5)).expect("still serving");
    link.move_to(&MoveRequest {
        targets: vec![("roll".into(), 0.1)],
        ..Default::default()
    })
    .expect("still obeys");
}

#[test]
fn a_wrong_token_is_refused() {
    let server = start_server("right", 1.0);
    let err = TcpLink::connect(&server.addr, "wrong", Duration::from_secs(5))
        .err()
        .expect("refused");
    assert!(err.to_string().contains("unauthorized"), "{err}");
}

#[test]
fn carm_sim_refuses_to_start_without_a_token_or_on_a_public_address() {
    let out = Command::new(env!("CARGO_BIN_EXE_autocbct"))
        .args(["carm-sim", "--listen", "127.0.0.1:0"])
        .env_remove("AUTOCBCT_CARM_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("token is required"));
    let out = Command::new(env!("CARGO_BIN_EXE_autocbct"))
        .args(["carm-sim", "--listen", "0.0.0.0:0", "--token", "x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not loopback"));
}

/// A raw client on the link: `hello` as `client` (token "tok"), then a long move of the propeller
/// (to 2 rad), and no heartbeat. Returns the stream and a reader of the server's lines.
fn raw_client_moving(server: &Server, client: &str) -> (TcpStream, BufReader<TcpStream>) {
    let mut s = TcpStream::connect(&server.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let reader = BufReader::new(s.try_clone().unwrap());
    writeln!(
        s,
        r#"{{"type":"hello","v":1,"id":1,"token":"tok","client":"{client}"}}"#
    )
    .unwrap();
    writeln!(
        s,
        r#"{{"type":"move","v":1,"id":2,"targets":{{"propeller":2.0}}}}"#
    )
    .unwrap();
    (s, reader)
}

#[test]
fn a_silent_client_trips_the_watchdog_and_the_motion_stops() {
    let server = start_server("tok", 1.0);
    let (_link, mut reader) = raw_client_moving(&server, "silent");
    // No heartbeats from here on: read states until the watchdog's fault appears.
    let start = Instant::now();
    let mut line = String::new();
    let mut stopped_after = None;
    while start.elapsed() < Duration::from_secs(5) {
        line.clear();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        if v["type"] == "state" && v["fault"].as_str().is_some_and(|f| f.contains("watchdog")) {
            stopped_after = Some(start.elapsed().as_secs_f64());
            break;
        }
    }
    let t = stopped_after.expect("the watchdog stopped the motion");
    assert!(t > 0.9 && t < 2.0, "watchdog after {t:.2} s");
}

/// A console that vanishes mid-move leaves nothing watching the way: the server stops the motion
/// its connection commanded the moment the connection closes (not a second later by the
/// watchdog, and not at the target).
#[test]
fn the_server_stops_the_motion_when_the_commanding_connection_closes() {
    let server = start_server("tok", 1.0);
    let (s, mut reader) = raw_client_moving(&server, "vanishing");
    let mut line = String::new();
    let start = Instant::now();
    loop {
        line.clear();
        assert!(
            reader.read_line(&mut line).unwrap() > 0,
            "the server closed"
        );
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        if v["type"] == "state" && v["moving"] == true {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "the move never started"
        );
    }
    s.shutdown(std::net::Shutdown::Both).unwrap();
    drop((s, reader));
    let (st, propeller) = at_rest(
        &server,
        "propeller",
        "the motion went on without its console",
    );
    let fault = st.fault.clone().unwrap_or_default();
    assert!(fault.starts_with("link closed"), "{fault:?}");
    assert!(propeller < 1.9, "it reached {propeller:.2} rad");
}

/// The console's side of the same: a link dropped while the C-arm moves sends `stop` before it
/// closes, so even a controller that ignored the closed connection would stop.
#[test]
fn a_link_dropped_mid_move_sends_stop_first() {
    let server = start_server("tok", 1.0);
    let mut link = TcpLink::connect(&server.addr, "tok", Duration::from_secs(5)).expect("connects");
    link.move_to(&MoveRequest {
        targets: vec![("propeller".into(), 2.0)],
        ..Default::default()
    })
    .expect("move accepted");
    assert!(wait_for(&link, Duration::from_secs(5), |st| st.moving));
    drop(link);
    let watcher = TcpLink::connect(&server.addr, "tok", Duration::from_secs(5)).expect("connects");
    assert!(
        wait_for(&watcher, Duration::from_secs(5), |st| {
            st.seq > 0 && !st.moving
        }),
        "the motion went on without its console"
    );
    let fault = watcher.state().fault.unwrap_or_default();
    assert_eq!(fault, "stopped by the operator");
}

/// A controller that acknowledges a move too late (after the console stopped waiting) may be
/// moving with no one watching: the console sends a stop and closes the link as lost, and the
/// C-arm is stopped short of the target.
#[test]
fn a_move_acknowledged_too_late_is_stopped_and_the_link_closed() {
    use common::proxy::Rule;
    let server = start_server("tok", 1.0);
    let proxy = common::proxy::start(&server.addr, |msg| {
        if msg["type"] == "move" {
            Rule::DelayAck(Duration::from_millis(2500))
        } else {
            Rule::Forward
        }
    });
    let mut link = TcpLink::connect(&proxy, "tok", Duration::from_secs(5)).expect("connects");
    // The base turns at 15°/s: 1.5 rad would take about 6 s.
    let err = link
        .move_to(&MoveRequest {
            targets: vec![("base_yaw".into(), 1.5)],
            ..Default::default()
        })
        .expect_err("no acknowledgement within 2 s");
    let text = err.to_string();
    assert!(
        text.contains("did not answer") && text.contains("a stop was sent"),
        "{text}"
    );
    // The link is closed as lost: its fault says so, and it takes no further command.
    let fault = link.state().fault.unwrap_or_default();
    assert!(fault.starts_with("link lost"), "{fault}");
    assert!(!link.state().moving);
    let again = link.move_to(&MoveRequest {
        targets: vec![("propeller".into(), 0.5)],
        ..Default::default()
    });
    assert!(again.is_err(), "a lost link takes no move");
    // The controller itself, asked directly: the move it began was stopped, well short.
    let (st, base_yaw) = at_rest(&server, "base_yaw", "the late move went on");
    assert_eq!(st.fault.as_deref(), Some("stopped by the operator"));
    assert!(base_yaw < 1.0, "it went to {base_yaw:.2} rad");
}

/// A controller that drives another C-arm (the ceiling one, while the console's model is the
/// floor one) is refused when the link is made, naming both joint lists: the collision check
/// and the plan read its positions in the model's order, and would check another pose than
/// the one it is in. The panel keeps driving its own simulator.
#[test]
fn a_controller_with_other_joints_is_refused_when_the_link_is_made() {
    use autocbct::app::carm_panel::CArmPanel;
    use autocbct::app::status::Severity;
    use autocbct::carm::BuiltinCArm;
    let server = start_server_with("s3cret", 10.0, &["--carm", "ceiling"]);
    let mut panel = CArmPanel::builtin(BuiltinCArm::Floor).unwrap();
    panel.set_controller_link(&server.addr, "s3cret");
    panel.connect();
    let mut scene = autocbct::render3d::Scene::default();
    let start = Instant::now();
    let mut said = Vec::new();
    while said.is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no word of the connection"
        );
        std::thread::sleep(Duration::from_millis(20));
        panel.tick(0.02, &mut scene);
        said = panel.take_said();
    }
    let (severity, text) = &said[0];
    assert_eq!(*severity, Severity::Error, "{text}");
    assert!(
        text.contains(&format!(
            "Connection to the controller at {} refused",
            server.addr
        )) && text.contains("its joints are rail_longitudinal, rail_lateral, column_yaw")
            && text.contains("the C-arm model's are"),
        "{text}"
    );
    assert_eq!(panel.controller(), None, "still the built-in simulator");
}

/// A controller that keeps sending lines the console cannot read as states (garbled, or of a
/// version it does not speak) is not a live link: it is lost once no state has come for the
/// link timeout, and the console shuts the connection down, so that the controller sees it
/// close (and stops a motion at once).
#[test]
fn a_controller_whose_states_turn_to_garbage_is_lost_and_its_connection_closed() {
    use std::sync::atomic::{AtomicBool, Ordering};
    // Once set, every state the controller sends becomes a line that is not one.
    static GARBLE: AtomicBool = AtomicBool::new(false);
    let server = start_server("tok", 1.0);
    let (addr, console_closed) = common::proxy::start_rewriting(
        &server.addr,
        |_| common::proxy::Rule::Forward,
        |line| {
            if GARBLE.load(Ordering::Relaxed) && line.contains("\"state\"") {
                line.replace('{', "[")
            } else {
                line.to_owned()
            }
        },
    );
    let link = TcpLink::connect(&addr, "tok", Duration::from_secs(5)).expect("connects");
    assert!(wait_for(&link, Duration::from_secs(2), |s| s.seq > 0));
    assert!(link.state().fault.is_none());
    GARBLE.store(true, Ordering::Relaxed);
    let garbled = Instant::now();
    let lost = wait_for(&link, Duration::from_secs_f64(LINK_TIMEOUT_S + 2.0), |s| {
        s.fault
            .as_deref()
            .is_some_and(|f| f.starts_with("link lost: no state from the controller"))
    });
    let took = garbled.elapsed().as_secs_f64();
    assert!(
        lost && took <= LINK_TIMEOUT_S + 0.5,
        "lost = {lost} after {took:.2} s: {:?}",
        link.state().fault
    );
    // The heartbeats stop too: the connection is shut down, not left open.
    let start = Instant::now();
    while !console_closed.load(Ordering::Relaxed) && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        console_closed.load(Ordering::Relaxed),
        "the console kept the lost connection open"
    );
}
