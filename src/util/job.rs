//! One piece of work on a named background thread, whose result the UI thread picks up when it
//! is ready, without waiting: the route check of "Move to target", the move watch's checks.
//! The channel holds the one result; a job dropped before it finishes is simply not waited for
//! (its thread finishes and its result is thrown away).

use std::sync::mpsc::{Receiver, TryRecvError, sync_channel};

/// A background job and, once it is done, its result.
pub struct Job<T> {
    /// The channel, until the result (or the thread's end) came through it.
    rx: Option<Receiver<T>>,
    done: Option<Result<T, Ended>>,
}

/// The job's thread ended without a result (it panicked).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ended;

impl<T: Send + 'static> Job<T> {
    /// Runs `work` on a thread named `name`.
    pub fn spawn(name: &str, work: impl FnOnce() -> T + Send + 'static) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel(1);
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                // Whoever started the job may have dropped it: nobody waits.
                let _ = tx.send(work());
            })?;
        Ok(Self {
            rx: Some(rx),
            done: None,
        })
    }
}

impl<T> Job<T> {
    /// True once the job is done (its result is kept for [`Self::take`]).
    pub fn ready(&mut self) -> bool {
        if let Some(rx) = &self.rx {
            self.done = match rx.try_recv() {
                Ok(r) => Some(Ok(r)),
                Err(TryRecvError::Empty) => return false,
                Err(TryRecvError::Disconnected) => Some(Err(Ended)),
            };
            self.rx = None;
        }
        self.done.is_some()
    }

    /// The result, once the job is done (once: then `None`).
    pub fn take(&mut self) -> Option<Result<T, Ended>> {
        self.ready();
        self.done.take()
    }

    /// Waits for the result (`Err(Ended)` when it was taken already).
    pub fn wait(&mut self) -> Result<T, Ended> {
        if let Some(rx) = self.rx.take() {
            return rx.recv().map_err(|_| Ended);
        }
        self.done.take().unwrap_or(Err(Ended))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_gives_its_result_once_and_a_panicked_one_says_so() {
        let mut job = Job::spawn("test-job", || 7).unwrap();
        assert_eq!(job.wait(), Ok(7));
        let mut job = Job::spawn("test-job", || 8).unwrap();
        while !job.ready() {
            std::thread::yield_now();
        }
        assert_eq!(job.take(), Some(Ok(8)));
        assert_eq!(job.take(), None, "taken once");
        let mut job = Job::<u8>::spawn("test-job", || panic!("on purpose")).unwrap();
        assert_eq!(job.wait(), Err(Ended));
    }
}
