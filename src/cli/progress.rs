//! Progress display on stderr with indicatif: the command's own spinner ([`spinner`]) and, below
//! it, a bar with counts and an ETA for each long library step ([`rigsynth::progress::Task`]:
//! reading the dataset, training, validation, evaluation, a batch). Drawn only when stderr is a
//! terminal (indicatif hides itself otherwise) and never under `-q`; at most [`MAX_BARS`] bars
//! at once, so parallel nested steps do not fill the screen.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rigsynth::progress::{Counter, Observer};

/// Step bars shown at once (an outer step and the one inside it).
const MAX_BARS: usize = 2;

/// Every bar of the process, drawn together on stderr.
fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// Installs the step bars as the library's progress observer (hidden under `quiet`).
pub fn install(quiet: bool) {
    if quiet {
        bars().set_draw_target(ProgressDrawTarget::hidden());
    }
    rigsynth::progress::set_observer(Box::new(Bars {
        shown: Arc::new(AtomicUsize::new(0)),
    }));
}

/// A spinner with a message, in the same display as the step bars.
pub fn spinner(message: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = bars().add(ProgressBar::new_spinner());
    bar.set_style(ProgressStyle::with_template("{spinner} {msg} [{elapsed}]").unwrap_or_else(|_| ProgressStyle::default_spinner()));
    bar.set_message(message.to_string());
    bar.enable_steady_tick(Duration::from_millis(120));
    bar
}

/// Writes a line to stdout without tearing the bars drawn on stderr.
pub fn print_line(line: std::fmt::Arguments<'_>) {
    bars().suspend(|| write_stdout(line));
}

/// Writes `line` and a newline to stdout. A closed stdout (the reader of a pipe gone) drops the
/// line; any other failure is said once on stderr. Never panics, unlike `println!`.
pub fn write_stdout(line: std::fmt::Arguments<'_>) {
    use std::io::Write;
    static SAID: std::sync::Once = std::sync::Once::new();
    if let Err(e) = writeln!(std::io::stdout().lock(), "{line}") {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            SAID.call_once(|| eprintln!("warning: cannot write to stdout: {e}"));
        }
    }
}

/// Where log lines go: stderr, with the bars lifted off while a line is written (the fmt layer
/// writes each event in one piece).
pub struct LogWriter;

impl std::io::Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        bars().suspend(|| std::io::stderr().write_all(buf))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

struct Bars {
    shown: Arc<AtomicUsize>,
}

impl Observer for Bars {
    fn begin(&self, what: &str, total: u64) -> Box<dyn Counter> {
        if self.shown.fetch_add(1, Ordering::SeqCst) >= MAX_BARS {
            self.shown.fetch_sub(1, Ordering::SeqCst);
            return Box::new(Unshown);
        }
        let bar = bars().add(if total > 0 {
            ProgressBar::new(total)
        } else {
            ProgressBar::new_spinner()
        });
        let template = if total > 0 {
            "  {msg} {wide_bar} {pos}/{len} [{elapsed} elapsed, {eta} left]"
        } else {
            "  {spinner} {msg} {pos} [{elapsed}]"
        };
        bar.set_style(ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()));
        bar.set_message(what.to_string());
        bar.enable_steady_tick(Duration::from_millis(250));
        Box::new(Shown {
            bar,
            shown: self.shown.clone(),
        })
    }
}

/// A step's bar; cleared when the step ends.
struct Shown {
    bar: ProgressBar,
    shown: Arc<AtomicUsize>,
}

impl Counter for Shown {
    fn advance(&self, n: u64) {
        self.bar.inc(n);
    }
}

impl Drop for Shown {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
        bars().remove(&self.bar);
        self.shown.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A step not drawn (too many at once).
struct Unshown;

impl Counter for Unshown {
    fn advance(&self, _: u64) {}
}
