//! A pool of per-worker scratch objects for stage functions that need mutable state.

use std::sync::Mutex;

/// Reusable mutable workers (for example one ODE solver each) shared by the threads of a
/// parallel pass. Solvers are often `Send` but not `Sync`; a `Workers` is `Sync`, so a stage
/// function can hold one and still be called from many threads.
///
/// [`Workers::with`] takes an idle worker (creating one with `init` if none is idle), runs the
/// closure on it and puts it back, so at most one worker per concurrently running thread is
/// ever created. The stage function must not let a worker's history influence results (reset
/// or re-initialise it on every call); otherwise results would depend on scheduling.
pub struct Workers<T> {
    init: Box<dyn Fn() -> Result<T, String> + Send + Sync>,
    idle: Mutex<Vec<T>>,
}

impl<T: Send> Workers<T> {
    /// A pool that creates workers with `init` on demand.
    pub fn new(init: impl Fn() -> Result<T, String> + Send + Sync + 'static) -> Workers<T> {
        Workers {
            init: Box::new(init),
            idle: Mutex::new(Vec::new()),
        }
    }

    /// Runs `f` on an idle worker. Fails only if a new worker had to be created and `init`
    /// failed. A worker whose closure panicked is dropped rather than reused.
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> Result<R, String> {
        let taken = self.lock().pop();
        let mut worker = match taken {
            Some(w) => w,
            None => (self.init)()?,
        };
        let r = f(&mut worker);
        self.lock().push(worker);
        Ok(r)
    }

    /// Number of workers created so far that are currently idle.
    pub fn idle_count(&self) -> usize {
        self.lock().len()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<T>> {
        // A poisoned lock only means another thread panicked while pushing or popping; the
        // vector itself is still valid.
        self.idle.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl<T> std::fmt::Debug for Workers<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workers").finish_non_exhaustive()
    }
}
