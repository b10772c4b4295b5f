//! Helpers shared by the end-to-end tests: free loopback ports, bounded waits on the `psi`
//! processes a test starts (killed by pid if they overstay).
#![allow(dead_code)]

use std::process::{Child, Output};
use std::time::{Duration, Instant};

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Wait at most `limit` for `child`; one still running then is killed (it is ours) and its
/// output returned with a failed status.
pub fn finish(mut child: Child, limit: Duration) -> Output {
    let t = Instant::now();
    while t.elapsed() < limit {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait_with_output().unwrap()
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Multi-process tests of one file take turns: on a 2-core machine, several runs of three or
/// four processes at once would only measure the scheduler.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}
