//! Progress of the pipeline, and cancellation: every stage reports to a [`ProgressSink`], whose
//! answer may stop the run. The answer is a future so that a caller on the web can yield to the
//! event loop at each report (that is how a cancel message reaches a busy Web Worker); natively
//! and in tests a plain closure is a sink that never waits and never cancels.

use std::future::Future;
use std::ops::ControlFlow;

/// Progress of the solver: level, iteration within it, iterations of the level, current loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Level (0 = coarsest).
    pub level: usize,
    /// Number of levels.
    pub levels: usize,
    /// Iteration within the level.
    pub iteration: usize,
    /// Iterations of the level.
    pub iterations: usize,
    /// Loss at that iteration.
    pub loss: f64,
}

/// A stage of the pipeline, in the order they run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stage {
    /// Decoding the panorama.
    Decode,
    /// Loading the depth model and opening the solver backend.
    Model,
    /// ERP → six faces.
    Split,
    /// `done` of `total` faces predicted by the model.
    Inference { done: usize, total: usize },
    /// Merge, confidence and graph construction.
    Prepare,
    /// Seam alignment of the face scales.
    Align,
    /// The optimisation.
    Solve(Progress),
    /// Finished.
    Done,
}

impl Stage {
    /// Every stage's name, in order: the JS `Stage` union (npm/index.d.ts is tested against it).
    pub const NAMES: [&'static str; 8] = ["decode", "model", "split", "inference", "prepare", "align", "solve", "done"];

    /// The stage's name as the JS API spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Stage::Decode => "decode",
            Stage::Model => "model",
            Stage::Split => "split",
            Stage::Inference { .. } => "inference",
            Stage::Prepare => "prepare",
            Stage::Align => "align",
            Stage::Solve(_) => "solve",
            Stage::Done => "done",
        }
    }

    /// (done, total) within the stage.
    pub fn fraction(&self) -> (usize, usize) {
        match *self {
            Stage::Inference { done, total } => (done, total),
            Stage::Solve(p) => (p.iteration, p.iterations),
            Stage::Done => (1, 1),
            _ => (0, 1),
        }
    }
}

/// Receives progress; `Break` cancels the run (it then ends with a `Cancelled` error).
pub trait ProgressSink {
    /// Reports one stage; the run waits for the answer.
    fn report(&mut self, stage: Stage) -> impl Future<Output = ControlFlow<()>>;
}

/// A closure is a sink that never waits and never cancels.
impl<F: FnMut(Stage) + ?Sized> ProgressSink for F {
    fn report(&mut self, stage: Stage) -> impl Future<Output = ControlFlow<()>> {
        self(stage);
        std::future::ready(ControlFlow::Continue(()))
    }
}

/// Runs a future that never waits (the CPU path with a closure sink) to completion on this
/// thread; `None` if it would wait (an asynchronous GPU solver or a waiting sink: use an executor).
pub fn run_ready<T>(fut: impl Future<Output = T>) -> Option<T> {
    let mut fut = std::pin::pin!(fut);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    match fut.as_mut().poll(&mut cx) {
        std::task::Poll::Ready(v) => Some(v),
        std::task::Poll::Pending => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_closure_sink_continues_and_sees_every_stage() {
        let mut seen = Vec::new();
        let mut sink = |s: Stage| seen.push(s.name());
        for s in [Stage::Decode, Stage::Split, Stage::Done] {
            assert_eq!(run_ready(sink.report(s)), Some(ControlFlow::Continue(())));
        }
        assert_eq!(seen, ["decode", "split", "done"]);
        assert_eq!(Stage::Inference { done: 2, total: 6 }.fraction(), (2, 6));
        let p = Progress { level: 0, levels: 1, iteration: 0, iterations: 1, loss: 0.0 };
        let all = [
            Stage::Decode,
            Stage::Model,
            Stage::Split,
            Stage::Inference { done: 0, total: 6 },
            Stage::Prepare,
            Stage::Align,
            Stage::Solve(p),
            Stage::Done,
        ];
        assert_eq!(all.map(|s| s.name()), Stage::NAMES);
    }
}
