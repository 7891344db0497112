//! The `gmlg` command line behind `main.rs`: one module per command, the argument groups and
//! value parsers they share ([`args`]), and one error convention ([`fail`]): `error: …` on
//! stderr, exit 2 for bad usage or input, 1 for a run that failed.

pub mod analyze;
pub mod args;
pub mod bench;
pub mod fail;
pub mod gas;
pub mod gates;
pub mod pile;
pub mod record;
pub mod replay;
pub mod reproduce;
pub mod rules;
pub mod signals;
pub mod silo;
pub mod sweep;

/// A progress bar on stderr (hidden when `quiet`): a bar for a known `total`, a spinner for 0.
pub fn bar(total: u64, quiet: bool, unit: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = if total > 0 {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    let tmpl = if total > 0 {
        format!(
            "{{prefix}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {unit} ({{per_sec}}, ETA {{eta}})"
        )
    } else {
        format!("{{prefix}} [{{elapsed_precise}}] {{spinner}} {{pos}} {unit} ({{per_sec}})")
    };
    b.set_style(indicatif::ProgressStyle::with_template(&tmpl).expect("template"));
    b
}

/// A thread pool of `threads` workers (all cores when `None`).
pub fn pool(threads: Option<usize>) -> rayon::ThreadPool {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("thread pool")
}
