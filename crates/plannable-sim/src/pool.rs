//! Running many episodes across several worker processes in parallel.

use crate::env::RenderSettings;
use crate::error::SimError;
use crate::python::PythonEnv;
use crate::tasks::Task;
use crate::worker::MetaWorld;
use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};

/// The default number of parallel workers: the number of cores.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// A set of worker processes that runs jobs in parallel, one job at a time per
/// worker. A job names the task it needs; a worker re-makes its env only when
/// the task changes. A job whose worker dies is retried once on a fresh worker;
/// a second death is reported, never dropped.
pub struct Pool {
    python: PythonEnv,
    render: Option<RenderSettings>,
    jobs: usize,
}

impl Pool {
    /// A pool of `jobs` workers (at least one) with the given rendering.
    pub fn new(python: PythonEnv, render: Option<RenderSettings>, jobs: usize) -> Pool {
        Pool {
            python,
            render,
            jobs: jobs.max(1),
        }
    }

    /// The number of workers.
    pub fn jobs(&self) -> usize {
        self.jobs
    }

    /// Runs `work` on every item and hands each result to `on_result` on the
    /// calling thread as it arrives (in completion order, with the item's
    /// index). `on_result` returning `Break` stops the pool from starting
    /// further items; items already running finish first.
    pub fn run<I, R, E, W, C>(&self, items: Vec<I>, work: W, mut on_result: C)
    where
        I: PoolItem + Send + Sync,
        R: Send,
        E: JobError + Send,
        W: Fn(&mut MetaWorld, &I) -> Result<R, E> + Sync,
        C: FnMut(usize, &I, Result<R, E>) -> ControlFlow<()>,
    {
        let queue: Mutex<VecDeque<usize>> = Mutex::new((0..items.len()).collect());
        let stop = AtomicBool::new(false);
        let (tx, rx) = mpsc::channel::<(usize, Result<R, E>)>();
        let workers = self.jobs.min(items.len().max(1));
        std::thread::scope(|scope| {
            for _ in 0..workers {
                let tx = tx.clone();
                let (queue, stop, items, work) = (&queue, &stop, &items, &work);
                scope.spawn(move || {
                    let mut slot: Option<MetaWorld> = None;
                    loop {
                        if stop.load(Ordering::SeqCst) {
                            break;
                        }
                        let Some(i) = queue.lock().expect("queue lock").pop_front() else {
                            break;
                        };
                        let result = self.run_one(&mut slot, &items[i], work);
                        if tx.send((i, result)).is_err() {
                            break;
                        }
                    }
                });
            }
            drop(tx);
            for (i, result) in rx {
                if on_result(i, &items[i], result).is_break() {
                    stop.store(true, Ordering::SeqCst);
                }
            }
        });
    }

    /// Runs `work` on every item and returns the results in item order, or
    /// the first error (items already running finish first);
    /// `on_done` is called after each finished item, for progress.
    pub fn run_all<I, R, E, W>(
        &self,
        items: Vec<I>,
        work: W,
        mut on_done: impl FnMut(),
    ) -> Result<Vec<R>, E>
    where
        I: PoolItem + Send + Sync,
        R: Send,
        E: JobError + Send,
        W: Fn(&mut MetaWorld, &I) -> Result<R, E> + Sync,
    {
        let mut results: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
        let mut failure = None;
        self.run(items, work, |i, _, result| match result {
            Ok(r) => {
                results[i] = Some(r);
                on_done();
                ControlFlow::Continue(())
            }
            Err(e) => {
                failure = Some(e);
                ControlFlow::Break(())
            }
        });
        match failure {
            Some(e) => Err(e),
            None => Ok(results
                .into_iter()
                .map(|r| r.expect("every item ran"))
                .collect()),
        }
    }

    /// One item on this thread's worker, retried once on a fresh worker if
    /// the first one dies.
    fn run_one<I: PoolItem, R, E: JobError>(
        &self,
        slot: &mut Option<MetaWorld>,
        item: &I,
        work: &impl Fn(&mut MetaWorld, &I) -> Result<R, E>,
    ) -> Result<R, E> {
        let mut attempt = 0;
        loop {
            attempt += 1;
            let result = match self.env_for(slot, item.task()) {
                Ok(env) => work(env, item),
                Err(e) => Err(E::from(e)),
            };
            match result {
                Err(e) if e.worker_died() => {
                    *slot = None;
                    if attempt >= 2 {
                        return Err(e);
                    }
                    tracing::warn!("{e}; restarting the worker and retrying once");
                }
                other => return other,
            }
        }
    }

    fn env_for<'a>(
        &self,
        slot: &'a mut Option<MetaWorld>,
        task: Task,
    ) -> Result<&'a mut MetaWorld, SimError> {
        match slot {
            Some(env) if env.current_task() == Some(task) => {}
            Some(env) => env.make(task, self.render.as_ref())?,
            None => *slot = Some(MetaWorld::open(&self.python, task, self.render.as_ref())?),
        }
        Ok(slot.as_mut().expect("slot filled above"))
    }
}

/// The error of a pool job: anything a simulator error converts into, that
/// can tell whether the job failed because its worker died.
pub trait JobError: From<SimError> + std::fmt::Display {
    /// Whether the worker process died (the job is then retried once).
    fn worker_died(&self) -> bool;
}

impl JobError for SimError {
    fn worker_died(&self) -> bool {
        matches!(self, SimError::WorkerDied { .. })
    }
}

/// A unit of pool work: it names the task whose env it needs.
pub trait PoolItem {
    /// The task the job runs on.
    fn task(&self) -> Task;
}
