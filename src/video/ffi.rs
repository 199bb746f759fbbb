//! The little raw FFmpeg FFI that ffmpeg-next does not wrap (or wraps with `unwrap`s and leaks on error
//! paths): opening inputs and outputs, what a muxer can hold, stream side data (the display matrix),
//! codec tags and dispositions, packet/frame buffer management, and a `Send` swscale context. Every other file of `video/` stays on the safe API.

use std::ffi::{CStr, CString};
use std::ptr;
use std::sync::Once;

use ffmpeg::codec::packet::{Mut as _, Ref as _};
use ffmpeg::ffi as sys;
use ffmpeg::format::context::{Input, Output};
use ffmpeg::format::stream::{Stream, StreamMut};
use ffmpeg::{frame, Packet};
use ffmpeg_next as ffmpeg;

use crate::frame::{ColorMatrix, ColorSpec};

/// Registers devices (v4l2, lavfi …) once and keeps FFmpeg's own log to errors: everything we need to
/// report comes back as a `VideoError`, and FFmpeg's warnings would interleave with the CLI's output.
pub(super) fn init() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // `init` only registers devices and sets up error strings; it cannot fail on FFmpeg >= 5.
        let _ = ffmpeg::init();
        ffmpeg::log::set_level(ffmpeg::log::Level::Error);
        super::log::install();
    });
}

/// A C string from user text; FFmpeg would silently truncate at an interior NUL, so refuse it.
pub(super) fn c_string(what: &str, s: &str) -> Result<CString, String> {
    CString::new(s).map_err(|_| format!("{what} {s:?} contains a NUL byte"))
}

/// The text of an FFmpeg error code.
pub(super) fn error_text(code: i32) -> String {
    ffmpeg::Error::from(code).to_string()
}

/// Opens `url` (a path, a URL, `pipe:0`, a device) with an optional forced input format and
/// demuxer/device options, and reads the stream info. Unlike `ffmpeg::format::input`, it closes the
/// context when probing fails and never panics on odd strings.
pub(super) fn open_input(
    url: &str,
    format: Option<&str>,
    options: &[(String, String)],
) -> Result<Input, String> {
    init();
    let c_url = c_string("path", url)?;
    let fmt = match format {
        None => ptr::null(),
        Some(name) => {
            let c_name = c_string("input format", name)?;
            // SAFETY: `c_name` is a valid NUL-terminated string; the returned pointer refers to a
            // static demuxer description (or is null).
            let f = unsafe { sys::av_find_input_format(c_name.as_ptr()) };
            if f.is_null() {
                return Err(format!("unknown input format {name:?}"));
            }
            f
        }
    };
    let mut dict: *mut sys::AVDictionary = ptr::null_mut();
    for (k, v) in options {
        let (ck, cv) = (c_string("option", k)?, c_string("option value", v)?);
        // SAFETY: `dict` is null or a dictionary we own; av_dict_set copies key and value.
        let r = unsafe { sys::av_dict_set(&mut dict, ck.as_ptr(), cv.as_ptr(), 0) };
        if r < 0 {
            // SAFETY: `dict` is ours (or null) and is not used afterwards.
            unsafe { sys::av_dict_free(&mut dict) };
            return Err(format!("option {k}={v}: {}", error_text(r)));
        }
    }
    let mut ctx: *mut sys::AVFormatContext = ptr::null_mut();
    // SAFETY: `ctx` is null so FFmpeg allocates it; `fmt` is null or a static demuxer; `dict` is ours.
    // On failure avformat_open_input frees the context itself.
    let r = unsafe { sys::avformat_open_input(&mut ctx, c_url.as_ptr(), fmt, &mut dict) };
    let unused = dict_keys(dict);
    // SAFETY: whatever avformat_open_input left in `dict` is ours to free.
    unsafe { sys::av_dict_free(&mut dict) };
    if r < 0 {
        return Err(error_text(r));
    }
    if !unused.is_empty() {
        tracing::warn!(
            "video {url}: options not recognised by the input: {}",
            unused.join(", ")
        );
    }
    // SAFETY: `ctx` is a valid, opened input context.
    let r = unsafe { sys::avformat_find_stream_info(ctx, ptr::null_mut()) };
    if r < 0 {
        // SAFETY: `ctx` was opened above and is not used afterwards.
        unsafe { sys::avformat_close_input(&mut ctx) };
        return Err(format!("cannot read stream info: {}", error_text(r)));
    }
    // SAFETY: `ctx` is a valid, opened input context; `Input` takes sole ownership and closes it.
    Ok(unsafe { Input::wrap(ctx) })
}

fn dict_keys(dict: *mut sys::AVDictionary) -> Vec<String> {
    let mut keys = Vec::new();
    let mut entry: *mut sys::AVDictionaryEntry = ptr::null_mut();
    loop {
        // SAFETY: iterating a valid (or null) dictionary with the empty key and IGNORE_SUFFIX visits
        // every entry; entries stay valid until the dictionary is modified or freed.
        entry = unsafe { sys::av_dict_get(dict, c"".as_ptr(), entry, sys::AV_DICT_IGNORE_SUFFIX) };
        if entry.is_null() {
            return keys;
        }
        // SAFETY: `entry` is a valid entry whose key is a NUL-terminated string.
        keys.push(
            unsafe { CStr::from_ptr((*entry).key) }
                .to_string_lossy()
                .into_owned(),
        );
    }
}

/// Allocates an output context for `url` (`pipe:1` for stdout) with the muxer named `format` or guessed
/// from the extension, and opens its I/O unless the muxer does its own.
pub(super) fn open_output(url: &str, format: Option<&str>) -> Result<Output, String> {
    init();
    let c_url = c_string("path", url)?;
    let c_fmt = format.map(|f| c_string("format", f)).transpose()?;
    let mut ctx: *mut sys::AVFormatContext = ptr::null_mut();
    // SAFETY: `ctx` is null so FFmpeg allocates it; the strings outlive the call.
    let r = unsafe {
        sys::avformat_alloc_output_context2(
            &mut ctx,
            ptr::null(),
            c_fmt.as_ref().map_or(ptr::null(), |f| f.as_ptr()),
            c_url.as_ptr(),
        )
    };
    if r < 0 || ctx.is_null() {
        return Err(match format {
            Some(f) => format!("unknown output format {f:?}"),
            None => "cannot guess the container from the file name: give one (-f, --format: mp4, matroska, mpegts …)".to_string(),
        });
    }
    // SAFETY: `ctx` was just allocated with a muxer (`oformat` is set).
    let nofile = unsafe { (*(*ctx).oformat).flags } & sys::AVFMT_NOFILE != 0;
    if !nofile {
        // SAFETY: `(*ctx).pb` is null and is set by avio_open on success.
        let r = unsafe { sys::avio_open(&mut (*ctx).pb, c_url.as_ptr(), sys::AVIO_FLAG_WRITE) };
        if r < 0 {
            // SAFETY: `ctx` is ours, has no I/O open and is not used afterwards.
            unsafe { sys::avformat_free_context(ctx) };
            return Err(format!("cannot create: {}", error_text(r)));
        }
    }
    // SAFETY: `ctx` is a valid output context with its I/O opened; `Output` takes sole ownership and
    // closes the I/O and frees the context when dropped.
    Ok(unsafe { Output::wrap(ctx) })
}

/// Whether FFmpeg has a muxer named `format`, or, without one, a muxer for `url`'s name (its
/// extension), as [`open_output`] would choose it. Nothing is opened or allocated.
pub(super) fn has_muxer(url: &str, format: Option<&str>) -> Result<bool, String> {
    init();
    let c_url = c_string("path", url)?;
    let c_fmt = format.map(|f| c_string("format", f)).transpose()?;
    let (name, file) = match &c_fmt {
        Some(f) => (f.as_ptr(), ptr::null()),
        None => (ptr::null(), c_url.as_ptr()),
    };
    // SAFETY: the strings outlive the call, which only reads them and returns a pointer to one of
    // FFmpeg's static muxer descriptions, or null.
    let muxer = unsafe { sys::av_guess_format(name, file, ptr::null()) };
    Ok(!muxer.is_null())
}

/// Whether the output can seek (a file) or is a pipe, where mp4 has to be fragmented.
pub(super) fn output_is_seekable(output: &Output) -> bool {
    // SAFETY: `output` owns a valid context; `pb` is null (NOFILE muxer) or a valid AVIOContext.
    unsafe {
        let pb = (*output.as_ptr()).pb;
        !pb.is_null() && (*pb).seekable != 0
    }
}

/// The display rotation of a stream in degrees (counterclockwise, as `av_display_rotation_get`), from its
/// display matrix side data.
pub(super) fn stream_display_rotation(stream: &Stream) -> Option<f64> {
    let mut size = 0usize;
    // SAFETY: `stream` borrows a valid AVStream of a live context; the side data stays valid while the
    // stream is borrowed.
    let data = unsafe {
        sys::av_stream_get_side_data(
            stream.as_ptr(),
            sys::AVPacketSideDataType::AV_PKT_DATA_DISPLAYMATRIX,
            &mut size,
        )
    };
    if data.is_null() || size < 9 * 4 {
        return None;
    }
    // SAFETY: the display matrix is 9 int32 (checked size), allocated by av_malloc (aligned).
    let angle = unsafe { sys::av_display_rotation_get(data as *const i32) };
    angle.is_finite().then_some(angle)
}

/// Attaches a display matrix rotating by `degrees` (counterclockwise) to an output stream; muxers that
/// know rotation (mov/mp4) write it.
pub(super) fn set_stream_display_rotation(
    stream: &mut StreamMut,
    degrees: f64,
) -> Result<(), String> {
    // SAFETY: `stream` borrows a valid AVStream of an output context whose header is not written yet.
    let data = unsafe {
        sys::av_stream_new_side_data(
            stream.as_mut_ptr(),
            sys::AVPacketSideDataType::AV_PKT_DATA_DISPLAYMATRIX,
            9 * 4,
        )
    };
    if data.is_null() {
        return Err("cannot allocate the display matrix".into());
    }
    // av_display_rotation_set takes a clockwise angle, av_display_rotation_get returns a
    // counterclockwise one: negate so that reading the stream back gives `degrees`.
    // SAFETY: `data` points to 36 freshly allocated, suitably aligned bytes (av_malloc).
    unsafe { sys::av_display_rotation_set(data as *mut i32, -degrees) };
    Ok(())
}

/// Clears a stream-copied stream's codec tag so that the output muxer picks its own.
pub(super) fn clear_codec_tag(stream: &mut StreamMut) {
    // SAFETY: `stream` borrows a valid AVStream whose `codecpar` is always allocated.
    unsafe { (*(*stream.as_mut_ptr()).codecpar).codec_tag = 0 };
}

/// Whether the muxer of `output` can hold `codec` (FFmpeg's `avformat_query_codec` at normal
/// compliance): `None` when the muxer does not say (mpegts, ogg …). No muxer holds `Id::None` (a
/// stream whose codec FFmpeg does not know), although muxers whose data codec is "none" answer yes.
pub(super) fn output_holds(output: &Output, codec: ffmpeg::codec::Id) -> Option<bool> {
    // SAFETY: `output` owns a valid context whose `oformat` is a static muxer description.
    query_codec(unsafe { (*output.as_ptr()).oformat }, codec)
}

/// [`output_holds`] for the muxer named `muxer` (e.g. `matroska`), `None` also when there is none.
pub(super) fn muxer_holds(muxer: &str, codec: ffmpeg::codec::Id) -> Option<bool> {
    init();
    let c_name = c_string("format", muxer).ok()?;
    // SAFETY: the string outlives the call, which returns a static muxer description or null.
    let format = unsafe { sys::av_guess_format(c_name.as_ptr(), ptr::null(), ptr::null()) };
    if format.is_null() {
        return None;
    }
    query_codec(format, codec)
}

fn query_codec(format: *const sys::AVOutputFormat, codec: ffmpeg::codec::Id) -> Option<bool> {
    if codec == ffmpeg::codec::Id::None {
        return Some(false);
    }
    if format.is_null() {
        return None;
    }
    // SAFETY: `format` is a static muxer description; the call only reads it.
    let r = unsafe { sys::avformat_query_codec(format, codec.into(), sys::FF_COMPLIANCE_NORMAL) };
    (r >= 0).then_some(r > 0)
}

/// A stream's codec tag (e.g. `tmcd`, `gpmd`) as text, empty when it has none.
pub(super) fn codec_tag(stream: &Stream) -> String {
    // SAFETY: `stream` borrows a valid AVStream whose `codecpar` is always allocated.
    let tag = unsafe { (*(*stream.as_ptr()).codecpar).codec_tag };
    if tag == 0 {
        return String::new();
    }
    tag.to_le_bytes()
        .iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect::<String>()
        .trim_end()
        .to_string()
}

/// Sets a stream's disposition (default, forced, hearing impaired …), as copied from its input.
pub(super) fn set_disposition(stream: &mut StreamMut, disposition: i32) {
    // SAFETY: `stream` borrows a valid AVStream of an output whose header is not written yet.
    unsafe { (*stream.as_mut_ptr()).disposition = disposition };
}

/// Releases a packet's buffer before it is filled again (av_read_frame expects a blank packet).
pub(super) fn packet_unref(packet: &mut Packet) {
    // SAFETY: the packet is valid; unref leaves it blank and reusable.
    unsafe { sys::av_packet_unref(packet.as_mut_ptr()) };
}

/// Whether the demuxer marked a packet to be dropped after decoding (e.g. outside an mp4 edit list).
pub(super) fn packet_is_discard(packet: &Packet) -> bool {
    // SAFETY: reading a field of a valid packet.
    unsafe { (*packet.as_ptr()).flags & sys::AV_PKT_FLAG_DISCARD != 0 }
}

/// Makes a frame's buffers writable: a no-op when we hold the only reference (steady state), a copy when
/// an encoder still references the previous contents.
pub(super) fn frame_make_writable(frame: &mut frame::Video) -> Result<(), String> {
    // SAFETY: the frame is valid and has buffers (allocated by `frame::Video::new`).
    let r = unsafe { sys::av_frame_make_writable(frame.as_mut_ptr()) };
    if r < 0 {
        Err(format!("cannot make the frame writable: {}", error_text(r)))
    } else {
        Ok(())
    }
}

/// A swscale context converting one (format, size) to yuv420p at a given size, keeping the sample range
/// of YUV sources (swscale would otherwise turn yuvj* full range into limited).
pub(super) struct Scaler {
    ptr: *mut sys::SwsContext,
    key: (ffmpeg::format::Pixel, u32, u32, u32, u32),
}

// SAFETY: an SwsContext has no thread affinity; `Scaler` owns it uniquely (not Clone, no shared
// pointer) and only uses it through `&mut self`, so moving it to another thread is sound.
unsafe impl Send for Scaler {}

impl Scaler {
    pub(super) fn new(
        src: ffmpeg::format::Pixel,
        src_w: u32,
        src_h: u32,
        dst_w: u32,
        dst_h: u32,
        spec: ColorSpec,
        src_full_range: bool,
    ) -> Result<Scaler, String> {
        let src_fmt: sys::AVPixelFormat = src.into();
        // SAFETY: plain constructor call; a null return is handled.
        let ptr = unsafe {
            sys::sws_getContext(
                src_w as i32,
                src_h as i32,
                src_fmt,
                dst_w as i32,
                dst_h as i32,
                sys::AVPixelFormat::AV_PIX_FMT_YUV420P,
                sys::SWS_BICUBIC,
                ptr::null_mut(),
                ptr::null_mut(),
                ptr::null(),
            )
        };
        if ptr.is_null() {
            return Err(format!(
                "cannot convert {src:?} {src_w}x{src_h} to yuv420p {dst_w}x{dst_h}"
            ));
        }
        let cs = match spec.matrix {
            ColorMatrix::Bt709 => sys::SWS_CS_ITU709,
            ColorMatrix::Bt601 => sys::SWS_CS_ITU601,
        };
        // SAFETY: a descriptor points to FFmpeg's static pixel format table.
        let is_rgb = src
            .descriptor()
            .map(|d| unsafe { (*d.as_ptr()).flags } & sys::AV_PIX_FMT_FLAG_RGB as u64 != 0)
            .unwrap_or(false);
        let range = i32::from(src_full_range && !is_rgb);
        // SAFETY: `ptr` is a valid context; the coefficient tables are static.
        unsafe {
            let table = sys::sws_getCoefficients(cs);
            sys::sws_setColorspaceDetails(
                ptr,
                table,
                i32::from(src_full_range),
                table,
                range,
                0,
                1 << 16,
                1 << 16,
            );
        }
        Ok(Scaler {
            ptr,
            key: (src, src_w, src_h, dst_w, dst_h),
        })
    }

    /// Whether this context converts from `src` at this size to this size.
    pub(super) fn fits(
        &self,
        src: ffmpeg::format::Pixel,
        src_w: u32,
        src_h: u32,
        dst_w: u32,
        dst_h: u32,
    ) -> bool {
        self.key == (src, src_w, src_h, dst_w, dst_h)
    }

    /// Converts `src` into `dst` (a yuv420p frame of the destination size, made writable by the caller).
    pub(super) fn run(&mut self, src: &frame::Video, dst: &mut frame::Video) -> Result<(), String> {
        if !self.fits(
            src.format(),
            src.width(),
            src.height(),
            dst.width(),
            dst.height(),
        ) {
            return Err("converter used on a frame of another shape".into());
        }
        // SAFETY: both frames are valid with buffers matching the formats and sizes this context was
        // created for (checked above); `data`/`linesize` are the frames' own arrays.
        let r = unsafe {
            let s = src.as_ptr();
            let d = dst.as_mut_ptr();
            sys::sws_scale(
                self.ptr,
                (*s).data.as_ptr() as *const *const u8,
                (*s).linesize.as_ptr(),
                0,
                src.height() as i32,
                (*d).data.as_ptr(),
                (*d).linesize.as_ptr(),
            )
        };
        if r < 0 {
            Err(format!("pixel conversion failed: {}", error_text(r)))
        } else {
            Ok(())
        }
    }
}

impl Drop for Scaler {
    fn drop(&mut self) {
        // SAFETY: `ptr` was returned by sws_getContext and is freed exactly once.
        unsafe { sys::sws_freeContext(self.ptr) };
    }
}
