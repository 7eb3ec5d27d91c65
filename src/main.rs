//! The `rigsynth` binary: parse → run → exit code (0 ok, 1 failure, 2 usage).

mod cli;

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    // rigsynth parallelises across expressions and patches itself; keep faer's kernels serial so
    // results do not depend on the thread count.
    faer::set_global_parallelism(faer::Par::Seq);
    let level = if cli.quiet {
        "error"
    } else {
        match cli.verbose {
            0 => "warn",
            1 => "info",
            2 => "debug",
            _ => "trace",
        }
    };
    let filter = EnvFilter::try_from_env("RIGSYNTH_LOG").unwrap_or_else(|_| EnvFilter::new(format!("rigsynth={level},warn")));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| cli::progress::LogWriter)
        .with_ansi(cli::color_on_stderr());
    let json = cli.log_format == cli::LogFormat::Json;
    match cli.log_format {
        cli::LogFormat::Json => builder.json().init(),
        cli::LogFormat::Text => builder.with_target(false).init(),
    }
    match cli::run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            let message = said_once(&e);
            if json {
                // One JSON object like every other log line (a farm's log collector parses it).
                tracing::error!(error = %message, "{message}");
            } else {
                eprintln!("error: {message}");
            }
            ExitCode::from(1)
        }
    }
}

/// The error and its causes, each said once: a cause whose text the message already holds (an
/// I/O error quoted by the error that wraps it) is left out.
fn said_once(e: &anyhow::Error) -> String {
    let mut message = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !message.contains(&c) {
            message.push_str(": ");
            message.push_str(&c);
        }
    }
    message
}

#[cfg(test)]
mod tests {
    #[test]
    fn causes_are_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory (os error 2)");
        let e = anyhow::Error::new(io).context("/x.rsm: cannot access the model file: No such file or directory (os error 2)");
        assert_eq!(
            super::said_once(&e),
            "/x.rsm: cannot access the model file: No such file or directory (os error 2)"
        );
        let e = anyhow::anyhow!("bad bytes").context("a.obj: cannot read");
        assert_eq!(super::said_once(&e), "a.obj: cannot read: bad bytes");
    }
}
