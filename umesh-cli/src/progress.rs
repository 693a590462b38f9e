//! Progress on stderr: a bar per library stage, a spinner for the CLI's own
//! steps (reading, writing). Both draw only on a terminal (indicatif hides
//! itself when stderr is piped), so scripts and logs stay quiet.

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;
use std::time::Duration;

/// A bar fed by a library's `(stage, done, total)` callback.
pub struct Bar {
    bar: ProgressBar,
    stage: Mutex<String>,
}

impl Bar {
    pub fn new() -> Self {
        let bar = ProgressBar::new(1);
        bar.set_style(
            ProgressStyle::with_template("{msg:>24} [{bar:40}] {pos}/{len} {elapsed} (eta {eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.enable_steady_tick(Duration::from_millis(200));
        Self { bar, stage: Mutex::new(String::new()) }
    }

    /// The callback to hand to a library call.
    pub fn update(&self, stage: &str, done: u64, total: u64) {
        // A stage is named by its first word; the rest (level, loss) only
        // updates the message.
        let key = stage.split_whitespace().next().unwrap_or(stage);
        if let Ok(mut s) = self.stage.lock() {
            if *s != key {
                *s = key.to_string();
                self.bar.set_position(0);
            }
            self.bar.set_message(stage.to_string());
        }
        self.bar.set_length(total.max(1));
        self.bar.set_position(done);
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// A spinner with a message, for steps without a count.
pub struct Spinner(ProgressBar);

impl Spinner {
    pub fn new(message: String) -> Self {
        let s = ProgressBar::new_spinner();
        s.set_style(
            ProgressStyle::with_template("{spinner} {msg} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        s.set_message(message);
        s.enable_steady_tick(Duration::from_millis(100));
        Self(s)
    }

    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}
