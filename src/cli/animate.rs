//! `rigsynth animate --cache OUT/<name> --take TAKE... [--out DIR]`: drives a cache with takes
//! (Live Link Face CSV or rigsynth.take/1 JSON): per take, `DIR/<take>/` with the glb animated
//! and a USD layer over the cache's stage (see `rigsynth::take`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rigsynth::take::output::write_take;
use rigsynth::take::{read_take, take_name, DEFAULT_FPS};

#[derive(Debug, Args)]
pub struct AnimateArgs {
    /// The cache folder to drive (OUT/<name>, with a glb and/or a USD file).
    #[arg(long)]
    pub cache: PathBuf,
    /// A take: a Live Link Face CSV or a rigsynth.take/1 JSON file (repeat for several).
    #[arg(long = "take", required = true)]
    pub takes: Vec<PathBuf>,
    /// Where the take folders go [default: <cache>-takes beside the cache].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The take's name (one take only) [default: the file's stem].
    #[arg(long)]
    pub name: Option<String>,
    /// Frame rate of the CSV timecodes' frame field (Live Link Face records at 60).
    #[arg(long, default_value_t = DEFAULT_FPS)]
    pub fps: f64,
}

pub fn run(a: AnimateArgs) -> anyhow::Result<bool> {
    if a.name.is_some() && a.takes.len() > 1 {
        anyhow::bail!("--name names one take; {} were given", a.takes.len());
    }
    if !(a.fps.is_finite() && a.fps > 0.0) {
        anyhow::bail!("--fps {}: not a positive number", a.fps);
    }
    let out = match &a.out {
        Some(o) => o.clone(),
        None => {
            let dir = a
                .cache
                .canonicalize()
                .with_context(|| format!("{}: cannot open the cache", a.cache.display()))?;
            let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            dir.with_file_name(format!("{name}-takes"))
        }
    };
    let mut ok = true;
    for path in &a.takes {
        let name = a.name.clone().unwrap_or_else(|| take_name(path));
        if let Err(why) = rigsynth::cache::names::check_cache_name(&name) {
            anyhow::bail!("--name {name:?}: not a usable take name: {why}");
        }
        let result = read_take(path, a.fps).and_then(|take| write_take(&take, &name, &a.cache, &out).map(|r| (take, r)));
        match result {
            Ok((take, (report, dir))) => {
                say!(
                    "wrote take {} ({} frames, {:.2} s) to {}: {} of {} columns drive {} shapes{}",
                    name,
                    take.n_frames(),
                    take.duration(),
                    dir.display(),
                    report.mapping.iter().filter(|m| !m.shapes.is_empty()).count(),
                    report.mapping.len(),
                    report.mapping.iter().map(|m| m.shapes.len()).sum::<usize>(),
                    if report.unknown_columns.is_empty() {
                        String::new()
                    } else {
                        format!("; unknown columns: {}", report.unknown_columns.join(", "))
                    }
                );
                for note in &report.notes {
                    tracing::warn!("{}: {note}", name);
                }
            }
            Err(e) if a.takes.len() == 1 => return Err(e.into()),
            Err(e) => {
                tracing::error!("{e}");
                ok = false;
            }
        }
    }
    Ok(ok)
}
