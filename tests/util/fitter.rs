//! Fitters for the tests: `afmfit serve` as its own process (with its
//! options, signalled, waited for, killed when dropped), and the
//! configuration of one started in the test's own process.

use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The `afmfit` binary under test.
pub fn afmfit() -> Command {
    Command::new(env!("CARGO_BIN_EXE_afmfit"))
}

/// Runs `cmd` to the end, asserts it succeeded (showing its stderr if
/// not), returns its stdout.
pub fn stdout_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf8")
}

/// The options of an `afmfit serve` on loopback, in the order given.
#[derive(Clone, Debug)]
pub struct Serve {
    args: Vec<OsString>,
}

impl Serve {
    /// `afmfit serve --listen tcp/127.0.0.1:PORT`.
    pub fn on(port: u16) -> Serve {
        Serve {
            args: vec![
                "serve".into(),
                "--listen".into(),
                format!("tcp/127.0.0.1:{port}").into(),
            ],
        }
    }

    /// `--id ID`.
    pub fn id(self, id: &str) -> Serve {
        self.args(&["--id", id])
    }

    /// `--log-dir DIR`.
    pub fn log_dir(mut self, dir: &Path) -> Serve {
        self.args.push("--log-dir".into());
        self.args.push(dir.into());
        self
    }

    /// More arguments.
    pub fn args(mut self, args: &[&str]) -> Serve {
        self.args.extend(args.iter().map(OsString::from));
        self
    }

    /// The command, its standard streams left as [`Command`] has them
    /// (for `output()`, or a caller that sets them).
    pub fn command(&self) -> Command {
        let mut c = afmfit();
        c.args(&self.args);
        c
    }

    /// Started, its standard output piped (what it prints when it stops)
    /// and its standard error dropped.
    pub fn spawn(&self) -> Proc {
        Proc(
            self.command()
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        )
    }
}

/// A child process, killed when dropped (a failing test leaves nothing).
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// How a process ended, and what it printed.
#[derive(Debug)]
pub struct Exit {
    pub status: ExitStatus,
    pub stdout: String,
}

impl Exit {
    /// The log file `afmfit serve` printed last when it stopped.
    pub fn log_file(&self) -> PathBuf {
        PathBuf::from(
            self.stdout
                .lines()
                .last()
                .expect("serve prints its log file"),
        )
    }
}

impl Proc {
    /// `kill SIG PID` (e.g. `-TERM`, `-STOP`); asserts it was delivered.
    pub fn signal(&self, sig: &str) {
        let st = Command::new("kill")
            .args([sig, &self.0.id().to_string()])
            .status()
            .unwrap();
        assert!(st.success(), "kill {sig}");
    }

    /// SIGKILL, and the process reaped.
    pub fn kill(&mut self) {
        self.0.kill().unwrap();
        let _ = self.0.wait();
    }

    /// SIGTERM, then waits for the process to end.
    pub fn term(mut self) -> Exit {
        self.signal("-TERM");
        self.exit()
    }

    /// SIGTERM, then waits at most `t` for the process to end.
    pub fn wait_within_after_term(self, t: Duration) -> Exit {
        self.signal("-TERM");
        self.wait_within(t)
    }

    /// Waits at most `t` for the process to end (it was signalled).
    pub fn wait_within(mut self, t: Duration) -> Exit {
        let t0 = Instant::now();
        while self.0.try_wait().unwrap().is_none() {
            assert!(
                t0.elapsed() < t,
                "serve did not stop within {t:?} of SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        self.exit()
    }

    /// Its standard output to the end, and its exit status.
    fn exit(&mut self) -> Exit {
        let mut stdout = String::new();
        if let Some(mut o) = self.0.stdout.take() {
            o.read_to_string(&mut stdout).unwrap();
        }
        Exit {
            status: self.0.wait().unwrap(),
            stdout,
        }
    }
}

/// A fitter on loopback `port` with id `id`, logging to `log_dir`, every
/// other setting its default.
pub fn fitter_config(
    port: u16,
    log_dir: &std::path::Path,
    id: &str,
) -> afmfit::daemon::ServeConfig {
    afmfit::daemon::ServeConfig {
        fitter_id: id.into(),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        log_dir: log_dir.to_path_buf(),
        ..afmfit::daemon::ServeConfig::default()
    }
}
