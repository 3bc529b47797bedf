//! `afmfit`: command-line front end. One file per subcommand under
//! `cmd/` (`fit`, `info`, `export`, `synth`, `profile`, `serve`, `demo`,
//! `log`, `view`, `watch`);
//! the shared arguments and their conversion to library options are in
//! `cmd/args.rs`.

/// Writes a line to stderr, ignoring failure (unlike `eprintln!`, which
/// panics when stderr cannot be written, e.g. redirected onto a full
/// disk): for the long-running commands' own messages.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod cmd;
mod units;

use anyhow::Result;
use clap::{Parser, Subcommand};
use cmd::args::{PipelineArgs, PIPELINE_FLAGS_TYPED};

/// Fits elastic and viscoelastic (KVM) models to AFM force-indentation curves.
#[derive(Parser, Debug)]
#[command(version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Fit curves from files and write a result table.
    Fit(Box<cmd::fit::FitArgs>),
    /// Show what files hold: curves, segments, points, metadata.
    Info(cmd::info::InfoArgs),
    /// Write every curve of the files as the plain CSV `afmfit fit` reads
    /// (one file per curve, SI columns, metadata as `# key: value` lines).
    Export(cmd::export::ExportArgs),
    /// Write seeded synthetic KVM curves (known parameters) as CSV files.
    Synth(cmd::synth::SynthArgs),
    /// Run the streaming fitter: segments in over zenoh, fits out, MCAP log.
    Serve(Box<cmd::serve::ServeArgs>),
    /// Start the fitter, replay the shipped example curves through it over
    /// zenoh, print each fit as it arrives, leave an MCAP log.
    Demo(cmd::demo::DemoArgs),
    /// Summarise an MCAP log; export its fits; re-fit its raw segments.
    Log(Box<cmd::log::LogArgs>),
    /// Web page of a running fitter (live curves, fits, maps), of a
    /// recorded MCAP log, or of instrument files fitted on the spot.
    View(Box<cmd::view::ViewArgs>),
    /// Watch the folders an instrument saves to and publish every curve of
    /// every new file to the fitter over zenoh as it is written.
    Watch(Box<cmd::watch::WatchArgs>),
    /// Print the analysis profile (TOML) the given options make, for
    /// `--profile FILE` (e.g. `afmfit profile -m kvm --radius 5um > lab.toml`).
    Profile(Box<PipelineArgs>),
}

/// mimalloc instead of the system allocator: readers and results allocate
/// per curve, and glibc malloc was ~8 % of a force-map batch run (perf).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    afmfit::logging::init();
    use clap::{Args, CommandFactory, FromArgMatches};
    let matches = Cli::command().get_matches();
    // Pipeline flags given to `serve` replace the config file's pipeline.
    // Which pipeline flags were typed (not defaults): a profile file and
    // flags do not mix, and for `serve` either replaces the config file's.
    let typed = |with_profile: bool| {
        matches.subcommand().is_some_and(|(_, m)| {
            PipelineArgs::augment_args(clap::Command::new("x"))
                .get_arguments()
                .filter(|a| with_profile || a.get_id() != "profile")
                .any(|a| {
                    m.try_get_raw(a.get_id().as_str()).is_ok()
                        && m.value_source(a.get_id().as_str())
                            == Some(clap::parser::ValueSource::CommandLine)
                })
        })
    };
    let _ = PIPELINE_FLAGS_TYPED.set(typed(false));
    let pipeline_given = typed(true);
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    match run(cli, pipeline_given) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            if e.downcast_ref::<std::io::Error>().map(|io| io.kind())
                == Some(std::io::ErrorKind::BrokenPipe)
            {
                return std::process::ExitCode::SUCCESS;
            }
            note!("afmfit: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli, pipeline_given: bool) -> Result<()> {
    match cli.command {
        Command::Profile(args) => cmd::profile::run(&args),
        Command::Serve(args) => cmd::serve::run(*args, pipeline_given),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Log(args) => cmd::log::run(*args),
        Command::View(args) => cmd::view::run(*args),
        Command::Watch(args) => cmd::watch::run(*args),
        Command::Fit(args) => cmd::fit::run(*args),
        Command::Info(args) => cmd::info::run(args),
        Command::Export(args) => cmd::export::run(args),
        Command::Synth(args) => cmd::synth::run(args),
    }
}
