//! Many independent training runs on a few cores: a job queue served by `workers` threads, each
//! run single-threaded (small networks are fastest that way), with one progress bar per run.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::error::{Error, Result};

/// The number of workers to use: `requested`, or one per core when 0.
pub fn workers(requested: usize) -> usize {
    if requested > 0 {
        requested
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

// ---------------------------------------------------------------------------------------------
// Tasks of any kind (e.g. hierarchical runs next to flat ones), served by one queue.

/// Reports one finished epoch to a task's progress bar, with its test success if it had one.
pub type Tick<'t> = &'t mut dyn FnMut(Option<f64>);

/// A unit of work for [`run_tasks`]: its label, its epoch budget (for the bar) and the work.
pub struct Task<'a, T> {
    pub label: String,
    pub epochs: usize,
    pub work: Box<dyn FnOnce(Tick<'_>) -> Result<T> + Send + 'a>,
}

/// Run every task on `workers` threads; results in task order. Fails with the first error
/// (naming its task).
pub fn run_tasks<T: Send>(tasks: Vec<Task<'_, T>>, workers: usize, quiet: bool) -> Result<Vec<T>> {
    run_queue(tasks, workers, quiet, |task, multi| {
        let outcome = with_bar(multi, task.epochs, quiet, &task.label, task.work);
        (task.label, outcome)
    })
}

// ---------------------------------------------------------------------------------------------
// The queue both runners share.

/// One progress bar for a run of `epochs` epochs while `f` runs; `f` ticks it once per epoch.
fn with_bar<R>(
    multi: &MultiProgress,
    epochs: usize,
    quiet: bool,
    label: &str,
    f: impl FnOnce(Tick<'_>) -> R,
) -> R {
    let pb = multi.add(crate::progress::progress_bar(epochs as u64, quiet, label));
    let r = f(&mut |test| {
        pb.inc(1);
        if let Some(t) = test {
            pb.set_message(format!("test {t:.2}"));
        }
    });
    pb.finish_and_clear();
    multi.remove(&pb);
    r
}

/// Serve `items` to `workers` threads in order, each through `run_one`, which returns the
/// item's label and outcome; results in item order, an overall bar over all of them. After
/// the first failure no further item starts, and the first error (named by its label) is
/// returned.
fn run_queue<W: Send, T: Send>(
    items: Vec<W>,
    workers: usize,
    quiet: bool,
    run_one: impl Fn(W, &MultiProgress) -> (String, Result<T>) + Sync,
) -> Result<Vec<T>> {
    let n = items.len();
    let multi = if quiet {
        MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
    } else {
        MultiProgress::new()
    };
    let total = multi.add(ProgressBar::new(n as u64));
    total.set_style(
        ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} runs {elapsed_precise}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    total.set_prefix("all runs");
    let queue: Vec<Mutex<Option<W>>> = items.into_iter().map(|j| Mutex::new(Some(j))).collect();
    let results: Vec<Mutex<Option<Result<T>>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1).min(n.max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n || failed.load(Ordering::SeqCst) {
                    break;
                }
                let item = queue[i]
                    .lock()
                    .expect("queue")
                    .take()
                    .expect("item taken once");
                let (label, outcome) = run_one(item, &multi);
                let outcome = outcome.map_err(|e| {
                    failed.store(true, Ordering::SeqCst);
                    match e {
                        // Kept as they are: main maps them to their own exit codes.
                        Error::Interrupted | Error::Refused { .. } => e,
                        e => Error::Other(format!("run {label}: {e}")),
                    }
                });
                total.inc(1);
                *results[i].lock().expect("results") = Some(outcome);
            });
        }
    });
    total.finish_and_clear();
    let mut out = Vec::with_capacity(n);
    for r in results {
        match r.into_inner().expect("results") {
            Some(Ok(x)) => out.push(x),
            Some(Err(e)) => return Err(e),
            None => {
                return Err(Error::Other(
                    "a run was not started because another failed".into(),
                ))
            }
        }
    }
    Ok(out)
}
