//! `dlg-analyze`: parse the flags, run the command, map errors to exit codes.

use clap::{CommandFactory, FromArgMatches};

/// Every step allocates and frees buffers of the network's size; mimalloc serves them from
/// per-size free lists, without glibc's consolidation passes (benches/NOTES.md entry 7).
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    // Small networks run fastest single-threaded; seeds run in parallel instead (one per core).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    // `--version` says what the binary was built from and how it runs here (computed, so
    // leaked once: clap keeps static strings).
    let long_version: &'static str = Box::leak(
        dlg_analyze::build_info::current()
            .long_version()
            .into_boxed_str(),
    );
    let matches = dlg_analyze::cli::Cli::command()
        .long_version(long_version)
        .get_matches();
    let cli = match dlg_analyze::cli::Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    dlg_analyze::interrupt::install();
    // A bad DLG_ANALYZE_KERNELS fails here, with its name, before any work.
    let result = dlg_analyze::model::kernels::from_env().and_then(|_| dlg_analyze::cli::run(cli));
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
