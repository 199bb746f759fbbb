//! Every warning of a run, counted: a warning means the result is not quite what was asked for (a
//! truncated input, surplus landmark rows, a frame filled because a check failed …). The command line
//! installs [`Counter`] beside its log output, puts the messages in the run's report, and with
//! `--strict` turns any warning into a non-zero exit.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::Context;
use tracing_subscriber::Layer;

static COUNT: AtomicUsize = AtomicUsize::new(0);
/// The first messages, verbatim (a run that warns on every frame keeps only these).
static FIRST: Mutex<Vec<String>> = Mutex::new(Vec::new());
const KEEP: usize = 20;

/// Counts the `WARN` events of fat's own targets, whatever the log filter shows.
pub struct Counter;

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }
}

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        if *meta.level() != Level::WARN || !meta.target().starts_with("fat") {
            return;
        }
        let mut m = Message(String::new());
        event.record(&mut m);
        note(m.0);
    }
}

/// Counts a warning that is not logged through `tracing`.
pub fn note(message: String) {
    COUNT.fetch_add(1, Ordering::SeqCst);
    if let Ok(mut first) = FIRST.lock() {
        if first.len() < KEEP {
            first.push(message);
        }
    }
}

/// How many warnings so far.
pub fn count() -> usize {
    COUNT.load(Ordering::SeqCst)
}

/// The first warnings' messages.
pub fn messages() -> Vec<String> {
    FIRST.lock().map(|f| f.clone()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use tracing_subscriber::layer::SubscriberExt;

    #[test]
    fn warnings_of_fat_are_counted_with_their_messages_and_others_are_not() {
        let subscriber = tracing_subscriber::registry().with(super::Counter);
        let before = super::count();
        tracing::subscriber::with_default(subscriber, || {
            tracing::warn!(target: "fat::video", "the input ended early after {} frames", 46);
            tracing::info!(target: "fat::video", "not a warning");
            tracing::warn!(target: "other_crate", "not ours");
        });
        assert_eq!(super::count() - before, 1);
        assert!(super::messages()
            .iter()
            .any(|m| m == "the input ended early after 46 frames"));
    }
}
