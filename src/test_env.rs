//! What the unit tests need from the machine, and how they say that they skip without it: the real
//! data in `../shared/data`, the `ffmpeg` command line, the dlib model. A test that skips prints why;
//! with `FAT_REQUIRE_ALL=1` (CI) a skip is a failure, so that a missing resource cannot hide a test.
//! The integration tests have the same rule in `tests/common/mod.rs`.

use std::path::{Path, PathBuf};

/// Says that a test skips and why, or fails it when `FAT_REQUIRE_ALL=1`.
pub(crate) fn skip(message: &str) {
    if std::env::var("FAT_REQUIRE_ALL").as_deref() == Ok("1") {
        panic!("{message} (FAT_REQUIRE_ALL=1: nothing may skip)");
    }
    eprintln!("{message}");
}

/// `../shared/data/SUB` (the real face data), or `None` after saying that `test` skips.
pub(crate) fn shared_data(test: &str, sub: &str) -> Option<PathBuf> {
    let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")).join(sub);
    if p.exists() {
        Some(p)
    } else {
        skip(&format!("{test}: skipped: {} is absent", p.display()));
        None
    }
}

/// Whether the `ffmpeg` command line runs (after saying that `test` skips, when it does not).
pub(crate) fn ffmpeg_cli(test: &str) -> bool {
    let ok = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(&format!(
            "{test}: skipped: the ffmpeg command line is not installed"
        ));
    }
    ok
}
