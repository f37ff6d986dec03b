//! The operator's part of a real robot's run: the optimizer's `--confirm-support` requests
//! (`slimdog_rundir::support::SupportRequest` lines on its stdout) forwarded to the supervisor
//! as [`Prompt`]s, the operator's answers read from stdin, and the optimizer's other output
//! kept in its log.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{ChildStdin, ChildStdout};
use std::sync::mpsc::Sender;

use slimdog_rundir::support::SupportRequest;

use super::signal::stop_requested;

/// A support request for the operator: the trial, its support height, and where the answer
/// (go on or stop) goes.
pub(super) type Prompt = (u32, Option<f64>, Sender<bool>);

/// A line from stdin, or `None` when a stop was asked (Ctrl-C) or stdin closed: the prompt
/// waits in 100 ms polls so that a signal ends it at once.
pub(super) fn read_answer() -> Option<String> {
    loop {
        if stop_requested() {
            return None;
        }
        let mut pfd = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll on one pollfd we own.
        let ready = unsafe { libc::poll(&mut pfd, 1, 100) };
        if ready > 0 {
            let mut line = String::new();
            return match std::io::stdin().read_line(&mut line) {
                Ok(n) if n > 0 => Some(line),
                _ => None,
            };
        }
    }
}

/// A support request of the optimizer's `--confirm-support`, passed to the operator.
pub(super) fn forward_optimizer_output(
    stdout: ChildStdout,
    mut stdin: ChildStdin,
    out_path: PathBuf,
    prompt: Sender<Prompt>,
) {
    let Ok(mut out) = File::create(&out_path) else {
        return;
    };
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { return };
        match SupportRequest::parse_line(&line) {
            Some(r) => {
                let (trial, support) = (r.trial, r.support_m());
                let (tx, rx) = std::sync::mpsc::channel();
                let ok = prompt.send((trial, support, tx)).is_ok() && rx.recv().unwrap_or(false);
                let answer = if ok { "ok\n" } else { "stop\n" };
                if stdin
                    .write_all(answer.as_bytes())
                    .and_then(|()| stdin.flush())
                    .is_err()
                {
                    return;
                }
            }
            None => {
                let _ = writeln!(out, "{line}");
            }
        }
    }
}
