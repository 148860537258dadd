//! The perception worker: a [`Pipeline`] run on a named thread ("perception"), its newest
//! snapshot behind an `Arc` for the UI and its commands over a bounded channel, or run inline,
//! one snapshot per UI frame, for scripted tests. The thread wakes the UI when a snapshot is
//! ready, so that the UI need not redraw on a timer to find it.

use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::source::{Command, Pipeline, Snapshot};

/// Runs a pipeline, in a thread or inline.
pub struct Worker {
    commands: SyncSender<Command>,
    latest: Arc<Mutex<Option<Arc<Snapshot>>>>,
    inline: Option<(Pipeline, Receiver<Command>)>,
    errors: Arc<Mutex<Option<String>>>,
    /// A label for the status bar.
    pub label: String,
    thread: Option<std::thread::JoinHandle<()>>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    /// The UI's context, woken by the thread when a snapshot is ready (so that the UI need not
    /// redraw on a timer to find it).
    waker: Arc<Mutex<Option<egui::Context>>>,
}

impl Worker {
    /// Starts a pipeline on a named thread ("perception").
    pub fn threaded(pipeline: Pipeline) -> Result<Self, String> {
        let (tx, rx) = sync_channel(32);
        let latest = Arc::new(Mutex::new(None));
        let errors = Arc::new(Mutex::new(None));
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let waker: Arc<Mutex<Option<egui::Context>>> = Arc::new(Mutex::new(None));
        let label = pipeline.label.clone();
        let (l, s, w) = (latest.clone(), stop.clone(), waker.clone());
        let thread = std::thread::Builder::new()
            .name("perception".into())
            .spawn(move || {
                let mut p = pipeline;
                let period = Duration::from_secs_f64(1.0 / p.fps());
                while !s.load(std::sync::atomic::Ordering::Relaxed) {
                    let start = Instant::now();
                    loop {
                        match rx.try_recv() {
                            Ok(c) => p.apply(c),
                            Err(TryRecvError::Empty) => break,
                            Err(TryRecvError::Disconnected) => return,
                        }
                    }
                    let snap = Arc::new(p.step());
                    if let Ok(mut g) = l.lock() {
                        *g = Some(snap);
                    }
                    if let Ok(w) = w.lock()
                        && let Some(ctx) = w.as_ref()
                    {
                        ctx.request_repaint();
                    }
                    if let Some(rest) = period.checked_sub(start.elapsed()) {
                        std::thread::sleep(rest);
                    }
                }
            })
            .map_err(|e| e.to_string())?;
        Ok(Self {
            commands: tx,
            latest,
            inline: None,
            errors,
            label,
            thread: Some(thread),
            stop,
            waker,
        })
    }

    /// Has the thread wake the UI whenever a snapshot is ready (nothing for an inline
    /// pipeline, which makes its snapshots in the UI's own frames).
    pub fn wake(&self, ctx: &egui::Context) {
        if let Ok(mut w) = self.waker.lock()
            && w.is_none()
        {
            *w = Some(ctx.clone());
        }
    }

    /// Runs the pipeline inline: [`Worker::tick`] produces one snapshot per call.
    pub fn inline(pipeline: Pipeline) -> Self {
        let (tx, rx) = sync_channel(32);
        let label = pipeline.label.clone();
        Self {
            commands: tx,
            latest: Arc::new(Mutex::new(None)),
            inline: Some((pipeline, rx)),
            errors: Arc::new(Mutex::new(None)),
            label,
            thread: None,
            stop: Arc::new(std::sync::atomic::AtomicBool::new(false)),
            waker: Arc::new(Mutex::new(None)),
        }
    }

    /// Sends a command; false when it was dropped (the worker far behind, or gone), with a log
    /// line. The caller keeps its own view of the worker as it was (a state not sent is sent
    /// again on the next frame; a pause not sent is not shown as made).
    pub fn send(&self, cmd: Command) -> bool {
        let sent = self.commands.try_send(cmd).is_ok();
        if !sent {
            log::warn!("perception worker busy: a command was dropped");
        }
        sent
    }

    /// For an inline worker: runs one frame. No-op when threaded.
    pub fn tick(&mut self) {
        if let Some((p, rx)) = &mut self.inline {
            while let Ok(c) = rx.try_recv() {
                p.apply(c);
            }
            let snap = Arc::new(p.step());
            if let Ok(mut g) = self.latest.lock() {
                *g = Some(snap);
            }
        }
    }

    /// The newest snapshot.
    pub fn latest(&self) -> Option<Arc<Snapshot>> {
        self.latest.lock().ok().and_then(|g| g.clone())
    }

    /// The inline pipeline (tests and tools).
    pub fn pipeline(&self) -> Option<&Pipeline> {
        self.inline.as_ref().map(|(p, _)| p)
    }

    /// An error the worker reported.
    pub fn error(&self) -> Option<String> {
        self.errors.lock().ok().and_then(|g| g.clone())
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}
