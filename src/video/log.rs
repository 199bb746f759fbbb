//! FFmpeg's log, routed through one callback: its errors are printed as before (FFmpeg's own
//! formatting, on stderr), and its warnings that say an input is cut short ("File ended prematurely",
//! "partial file", "truncated") are remembered per demuxer context, so that the decoder can warn that
//! the output holds only part of what was asked for (a truncated input otherwise ends like a complete
//! one, with exit 0).

use std::collections::HashSet;
use std::ffi::CStr;
use std::sync::Mutex;

use ffmpeg::ffi as sys;
use ffmpeg_next as ffmpeg;

thread_local! {
    /// Set while this thread runs [`quietly`]: its FFmpeg errors are not printed.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with this thread's FFmpeg errors not printed (a check whose failure fat words itself).
pub(super) fn quietly<T>(f: impl FnOnce() -> T) -> T {
    QUIET.with(|q| q.set(true));
    let out = f();
    QUIET.with(|q| q.set(false));
    out
}

/// Demuxer contexts (their addresses) that reported a premature end.
static ENDED_EARLY: Mutex<Option<HashSet<usize>>> = Mutex::new(None);

/// Whether an FFmpeg log line says that the input is cut short.
fn says_truncated(line: &str) -> bool {
    let l = line.to_ascii_lowercase();
    l.contains("ended prematurely") || l.contains("partial file") || l.contains("truncat")
}

/// # Safety
/// Called by FFmpeg with its own arguments; `vl` is consumed once, by `av_log_format_line2`.
unsafe extern "C" fn callback(
    ptr: *mut libc::c_void,
    level: libc::c_int,
    fmt: *const libc::c_char,
    vl: *mut sys::__va_list_tag,
) {
    if level > sys::AV_LOG_WARNING as libc::c_int || fmt.is_null() {
        return;
    }
    let mut buf = [0 as libc::c_char; 1024];
    let mut prefix: libc::c_int = 1;
    // SAFETY: FFmpeg's own arguments, passed on once; `buf` is large enough and NUL-terminated by
    // av_log_format_line2 (it truncates).
    unsafe {
        sys::av_log_format_line2(
            ptr,
            level,
            fmt,
            vl,
            buf.as_mut_ptr(),
            buf.len() as libc::c_int,
            &mut prefix,
        );
    }
    // SAFETY: NUL-terminated by av_log_format_line2.
    let line = unsafe { CStr::from_ptr(buf.as_ptr()) }.to_string_lossy();
    if says_truncated(&line) && !ptr.is_null() {
        if let Ok(mut set) = ENDED_EARLY.lock() {
            set.get_or_insert_with(HashSet::new).insert(ptr as usize);
        }
    }
    if level <= sys::AV_LOG_ERROR as libc::c_int && !QUIET.with(|q| q.get()) {
        use std::io::Write;
        // Never a panic across the FFI boundary: a failed write to stderr is ignored.
        let _ = std::io::stderr().write_all(line.as_bytes());
    }
}

/// Installs the callback (once, from `ffi::init`).
pub(super) fn install() {
    // SAFETY: `callback` has the signature FFmpeg expects and is reentrant.
    unsafe { sys::av_log_set_callback(Some(callback)) };
}

/// Whether the demuxer context at `ctx` reported that its input ended early; forgets it.
pub(super) fn take_ended_early(ctx: *const sys::AVFormatContext) -> bool {
    ENDED_EARLY
        .lock()
        .ok()
        .and_then(|mut s| s.as_mut().map(|set| set.remove(&(ctx as usize))))
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_phrases_of_a_cut_input_are_recognised() {
        assert!(super::says_truncated(
            "[matroska,webm @ 0x1] File ended prematurely\n"
        ));
        assert!(super::says_truncated(
            "[mov,mp4 @ 0x2] stream 0, offset 0xa630: partial file\n"
        ));
        assert!(!super::says_truncated("[h264 @ 0x3] no frame!\n"));
    }
}
