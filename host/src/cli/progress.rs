//! The progress display of `phitrace render`: a bar for the whole frame and
//! one per controller, drawn on stderr (indicatif hides it when stderr is
//! not a terminal), fed from the render's progress counters.

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use phitrace::render::Progress;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The bars, or nothing when the display is off (`-q`).
pub struct ProgressDisplay {
    bars: Option<(MultiProgress, ProgressBar, Vec<ProgressBar>)>,
    controllers: usize,
}

impl ProgressDisplay {
    /// Bars for a frame of `total` camera samples rendered by the controllers `names`.
    pub fn new(show: bool, total: u64, names: &[String]) -> ProgressDisplay {
        let bars = show.then(|| {
            let multi = MultiProgress::new();
            let style = |t: &str| ProgressStyle::with_template(t).expect("a valid template").progress_chars("=> ");
            let all = multi.add(ProgressBar::new(total));
            all.set_style(style("{elapsed_precise} [{bar:40}] {percent:>3}% all devices, eta {eta}"));
            let per = names
                .iter()
                .map(|name| {
                    let b = multi.add(ProgressBar::new(total));
                    b.set_style(style("         [{bar:40}] {percent:>3}% {msg}"));
                    b.set_message(name.clone());
                    b
                })
                .collect();
            (multi, all, per)
        });
        ProgressDisplay { bars, controllers: names.len() }
    }

    /// Run `work` with fresh progress counters, redrawing the bars every
    /// 100 ms until it returns, and cancelling it once `stop` reads true;
    /// the bars are cleared afterwards.
    pub fn run<R>(&self, stop: &AtomicBool, work: impl FnOnce(&Progress) -> R) -> R {
        let progress = Progress::for_controllers(self.controllers);
        let done = AtomicBool::new(false);
        let result = std::thread::scope(|s| {
            let (progress, done) = (&progress, &done);
            s.spawn(move || {
                while !done.load(Ordering::Relaxed) {
                    if stop.load(Ordering::Relaxed) {
                        progress.cancel();
                    }
                    if let Some((_, all, per)) = &self.bars {
                        all.set_position(progress.samples_done.load(Ordering::Relaxed));
                        for (b, d) in per.iter().zip(&progress.per_device) {
                            b.set_position(d.load(Ordering::Relaxed));
                        }
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            });
            let result = work(progress);
            done.store(true, Ordering::Relaxed);
            result
        });
        if let Some((multi, _, _)) = &self.bars {
            let _ = multi.clear();
        }
        result
    }
}
