//! `autocbct carm-sim` in a child process on a loopback port: the controller the link tests and
//! the console's controller test talk to.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// A running `carm-sim`, killed when dropped.
pub struct Server {
    /// The process (a test may kill it).
    pub child: Child,
    /// Where it listens.
    pub addr: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

/// Starts `carm-sim` with `token` at `time_scale` times real speed and waits for its address.
pub fn start_server(token: &str, time_scale: f64) -> Server {
    start_server_with(token, time_scale, &[])
}

/// The same, with more of `carm-sim`'s options (`["--carm", "ceiling"]`).
pub fn start_server_with(token: &str, time_scale: f64, more: &[&str]) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_autocbct"))
        .args([
            "carm-sim",
            "--listen",
            "127.0.0.1:0",
            "--token",
            token,
            "--time-scale",
            &time_scale.to_string(),
        ])
        .args(more)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("carm-sim starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .split("listening on ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect(&line)
        .to_owned();
    Server { child, addr }
}
