//! Command-line front end: clap types, one file per subcommand. Each subcommand turns its flags
//! into validated library settings, calls the library, and prints what a user needs.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by `-q`: the commands' own output (`say!`) is left out, errors are still written.
static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether `-q` was given.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// A line on stdout, as `println!` but without its panic when stdout is closed
/// (`rigsynth model info faces.rsm | head -1`): the line is dropped and the command goes on.
macro_rules! out {
    () => {
        out!("")
    };
    ($($arg:tt)*) => {
        $crate::cli::progress::write_stdout(format_args!($($arg)*))
    };
}

/// `out!` unless `-q` was given: what a command reports about its work (errors go to stderr
/// whatever `-q` says).
macro_rules! say {
    () => {
        say!("")
    };
    ($($arg:tt)*) => {
        if !$crate::cli::quiet() {
            $crate::cli::progress::print_line(format_args!($($arg)*));
        }
    };
}

pub mod animate;
pub mod batch;
pub mod bench;
pub mod choices;
pub mod dataset;
pub mod demo;
pub mod eval;
pub mod model;
pub mod progress;
pub mod register;
pub mod serve;
pub mod synth;
pub mod train;
pub mod watch;

use clap::{Parser, Subcommand};

/// rigsynth — a complete, identity-specific facial expression rig (blendshapes) from one neutral
/// face scan, with a global-local multilinear model (Wang, Bradley, Zafeiriou, Beeler).
///
/// Typical use: `rigsynth dataset synth --out faces` (or bring your own dataset),
/// `rigsynth train --dataset faces --out faces.rsm`, then synthesize rigs from neutral scans.
#[derive(Debug, Parser)]
#[command(name = "rigsynth", version, propagate_version = true, max_term_width = 100)]
pub struct Cli {
    /// More log output (-v: progress of each stage, -vv: debug, -vvv: trace).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
    /// Log format on stderr.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: Command,
}

/// Whether to colour what goes to stderr: only on a terminal, and never when `NO_COLOR` is set
/// (<https://no-color.org>).
pub fn color_on_stderr() -> bool {
    use std::io::IsTerminal;
    std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty()) && std::io::stderr().is_terminal()
}

/// How log lines are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line (for farm log collectors).
    Json,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The whole pipeline on built-in procedural faces: generate, train, evaluate, write a rig.
    Demo(demo::DemoArgs),
    /// Work with datasets: generate procedural faces, validate a dataset folder.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Train the global-local model from a dataset.
    Train(train::TrainArgs),
    /// Register a neutral scan (any topology, pose, scale) onto the model's template.
    Register(register::RegisterArgs),
    /// Synthesize an identity-specific expression rig from one neutral face.
    Synth(synth::SynthArgs),
    /// Synthesize the rigs of many scans (farm jobs): sharded, idempotent, errors per scan.
    Batch(batch::BatchArgs),
    /// The ingest daemon: scans dropped into ROOT/ingest/ become caches in ROOT/out/.
    Watch(watch::WatchArgs),
    /// The review page of an output folder: every cache with its preview, QC figures and a 3D
    /// viewer, and the failed scans with their reasons, on a local address.
    Serve(serve::ServeArgs),
    /// Drive a cache with takes (Live Link Face CSV, rigsynth.take/1 JSON): an animated glb and
    /// a USD layer per take.
    Animate(animate::AnimateArgs),
    /// Evaluate the methods on held-out identities of a dataset (paper §7).
    Eval(eval::EvalArgs),
    /// Inspect a trained model file.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Benchmarks (figures for docs/performance.md).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Runs the parsed command. `Ok(true)`: success; `Ok(false)`: ran, but something failed
/// (exit 1, already reported); `Err`: could not run (exit 1).
pub fn run(cli: Cli) -> anyhow::Result<bool> {
    let quiet = cli.quiet;
    QUIET.store(quiet, Ordering::Relaxed);
    if !matches!(cli.command, Command::Watch(_) | Command::Serve(_)) {
        // The daemon logs; it draws no bars.
        progress::install(quiet);
    }
    match cli.command {
        Command::Demo(a) => demo::run(a, quiet),
        Command::Dataset(c) => dataset::run(c, quiet),
        Command::Train(a) => train::run(a, quiet),
        Command::Register(a) => register::run(a, quiet),
        Command::Synth(a) => synth::run(a, quiet),
        Command::Batch(a) => batch::run(a, quiet),
        Command::Watch(a) => watch::run(a, quiet, cli.log_format == LogFormat::Json),
        Command::Serve(a) => serve::run(a),
        Command::Animate(a) => animate::run(a),
        Command::Eval(a) => eval::run(a, quiet),
        Command::Model(c) => model::run(c),
        Command::Bench(c) => bench::run(c),
    }
}
