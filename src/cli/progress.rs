//! The command line's observer of long work: indicatif bars on standard error (hidden when it is not a
//! terminal: CI, pipes), notes and training's epoch lines printed above them. The library reports
//! through `cfra::progress::Progress` and `cfra::train::Observer` and never prints; this is where it
//! shows.

use cfra::progress::Progress;
use cfra::train::{EpochLog, Observer};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;

/// Bars and lines on standard error.
#[derive(Default)]
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    fn with_bar(&self, f: impl FnOnce(&ProgressBar)) {
        if let Some(bar) = self.bar.lock().expect("progress lock").as_ref() {
            f(bar);
        }
    }

    /// Prints a line above the bar (or alone when none is drawn).
    fn line(&self, text: &str) {
        match self.bar.lock().expect("progress lock").as_ref() {
            Some(bar) if !bar.is_hidden() => bar.println(text),
            _ => eprintln!("{text}"),
        }
    }
}

impl Progress for Bars {
    fn start(&self, stage: &str, total: u64) {
        let bar = ProgressBar::new(total);
        if !std::io::stderr().is_terminal() {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>8} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(stage.to_string());
        *self.bar.lock().expect("progress lock") = Some(bar);
    }

    fn advance(&self, steps: u64) {
        self.with_bar(|b| b.inc(steps));
    }

    fn status(&self, text: &str) {
        self.with_bar(|b| b.set_message(text.to_string()));
    }

    fn finish(&self) {
        if let Some(bar) = self.bar.lock().expect("progress lock").take() {
            bar.finish_and_clear();
        }
    }

    fn note(&self, line: &str) {
        self.line(line);
    }
}

impl Observer for Bars {
    fn on_epoch(&self, row: &EpochLog, epochs: usize, _best: bool) {
        self.line(&format!(
            "epoch {:>3}/{epochs}: loss {:.4} (q {:.4}, cos {:.4}, sin {:.4}, width {:.4}), {} accuracy {:.1}%, {:.1}s",
            row.epoch,
            row.loss,
            row.loss_q,
            row.loss_cos,
            row.loss_sin,
            row.loss_width,
            row.val_set.split_whitespace().next().unwrap_or("val"),
            100.0 * row.val_accuracy,
            row.seconds
        ));
    }
}
