//! Many independent training runs on a few cores: a job queue served by `workers` threads, each
//! run single-threaded (small networks are fastest that way), each with its progress on a
//! [`Board`].

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use crate::error::{Error, Result};
pub use crate::progress::Board;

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

/// Run every task on `workers` threads, each with its progress on `board`; results in task
/// order. Fails with the first error (naming its task).
pub fn run_tasks<T: Send>(
    tasks: Vec<Task<'_, T>>,
    workers: usize,
    board: &Board,
) -> Result<Vec<T>> {
    run_queue(tasks, workers, |task| {
        let mut p = board.run(&task.label, task.epochs);
        let outcome = (task.work)(&mut |test| p.tick(test));
        p.finish(outcome.is_ok());
        (task.label, outcome)
    })
}

// ---------------------------------------------------------------------------------------------
// The queue.

/// Serve `items` to `workers` threads in order, each through `run_one`, which returns the
/// item's label and outcome; results in item order. After the first failure no further item
/// starts, and the first error (named by its label) is returned.
fn run_queue<W: Send, T: Send>(
    items: Vec<W>,
    workers: usize,
    run_one: impl Fn(W) -> (String, Result<T>) + Sync,
) -> Result<Vec<T>> {
    let n = items.len();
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
                let (label, outcome) = run_one(item);
                let outcome = outcome.map_err(|e| {
                    failed.store(true, Ordering::SeqCst);
                    match e {
                        // Kept as they are: main maps them to their own exit codes.
                        Error::Interrupted | Error::Refused { .. } => e,
                        e => Error::Other(format!("run {label}: {e}")),
                    }
                });
                *results[i].lock().expect("results") = Some(outcome);
            });
        }
    });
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
