//! The status codes and error messages of fat's C++ shims (`src/shim_status.h`, shared by the dlib
//! shim and the OpenCV one).

use std::ffi::c_int;

pub(crate) const FAT_OK: c_int = 0;
pub(crate) const FAT_ERR_IO: c_int = 1;
pub(crate) const FAT_ERR_FORMAT: c_int = 2;

/// Room for a shim's error message.
pub(crate) const ERR_LEN: usize = 512;

/// The NUL-terminated message a shim wrote into `buf`.
pub(crate) fn message(buf: &[u8]) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}
