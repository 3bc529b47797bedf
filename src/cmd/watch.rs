//! `afmfit watch`: the bridge on the instrument PC. Watches the folders
//! the instrument saves to and publishes every curve of every new file as
//! segments to the fitter over zenoh (see [`afmfit::watch`]).

use afmfit::watch::{WatchOptions, Watcher};
use afmfit::wire::WireEncoding;
use anyhow::Result;
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

/// Settings of `afmfit watch`.
#[derive(clap::Args, Debug)]
pub struct WatchArgs {
    /// Folders the instrument saves to, watched recursively.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    #[command(flatten)]
    pub zenoh: crate::cmd::args::ClientArgs,
    /// Instrument id of the segments (letters, digits, '_', '-', '.').
    #[arg(long, default_value = "instrument")]
    pub instrument: String,
    /// Only files whose path under the folder matches (repeatable; e.g.
    /// '*.jpk-force', 'map*/**/*.csv') [default: every file a reader
    /// claims by suffix].
    #[arg(long = "glob", value_name = "PATTERN")]
    pub globs: Vec<String>,
    /// Poll the folders every INTERVAL (e.g. 500ms, 2s) instead of using
    /// the operating system's notifications: for network shares, where
    /// notifications do not arrive.
    #[arg(long, value_name = "INTERVAL", value_parser = humantime::parse_duration)]
    pub poll: Option<Duration>,
    /// A file counts as complete once its size and modification time have
    /// not changed for this long and it reads.
    #[arg(long, default_value = "200ms", value_parser = humantime::parse_duration)]
    pub settle: Duration,
    /// A file that still does not read this long after it last changed is
    /// reported (one event, one log line) and left alone until it changes.
    #[arg(long, default_value = "10s", value_parser = humantime::parse_duration)]
    pub damaged_after: Duration,
    /// Send every file in the folders now, ignoring (and then replacing)
    /// the state file. Without it, a first start leaves the files already
    /// there alone and a restart sends only what is new or changed.
    #[arg(long)]
    pub from_start: bool,
    /// What was sent (JSON; its journal is FILE.journal), kept across
    /// restarts.
    #[arg(long, value_name = "FILE", default_value = "afmfit-watch-state.json")]
    pub state: PathBuf,
    /// Encoding of the segments.
    #[arg(long, default_value = "cbor", value_parser = ["json", "cbor"])]
    pub encoding: String,
    #[command(flatten)]
    pub read: crate::cmd::args::ReadArgs,
}

/// The library's options these flags give.
pub fn options(a: &WatchArgs) -> WatchOptions {
    WatchOptions {
        dirs: a.dirs.clone(),
        instrument: a.instrument.clone(),
        globs: a.globs.clone(),
        poll: a.poll,
        settle: a.settle,
        damaged_after: a.damaged_after,
        from_start: a.from_start,
        state: a.state.clone(),
        read: a.read.options(),
        encoding: if a.encoding == "json" {
            WireEncoding::Json
        } else {
            WireEncoding::Cbor
        },
    }
}

/// Runs `afmfit watch` until SIGINT/SIGTERM.
pub fn run(a: WatchArgs) -> Result<()> {
    let opts = options(&a);
    super::runtime()?.block_on(async move {
        // A zenoh client, not a peer: the fitter (or router) it connects to
        // then routes its events on to the view and other subscribers,
        // which a peer's own puts would not reach.
        let client = a.zenoh.client_with(&[("mode", "\"client\"")]).await?;
        let watcher = Watcher::start(opts.clone(), &client).await?;
        let mut out = std::io::stdout();
        let how = match opts.poll {
            Some(p) => format!("polling every {}", humantime::format_duration(p)),
            None => "file notifications".to_string(),
        };
        let dirs: Vec<String> = opts.dirs.iter().map(|d| d.display().to_string()).collect();
        // One line when ready: files written from now on are sent.
        writeln!(
            out,
            "afmfit watch: watching {} ({how}, settle {}); {} files already there left alone, {} to send; segments on {}; state {}",
            dirs.join(", "),
            humantime::format_duration(opts.settle),
            watcher.existing(),
            watcher.pending(),
            watcher.key(),
            opts.state.display()
        )?;
        out.flush()?;
        let s = watcher.run(super::shutdown_signal()).await?;
        writeln!(
            out,
            "afmfit watch: {} files read, {} curves ({} segments) sent, {} sent again after a restart, {} files and {} curves unreadable",
            s.files_read, s.curves_sent, s.segments_sent, s.curves_resent, s.files_unreadable, s.curves_unreadable
        )?;
        client.close().await;
        Ok(())
    })
}
