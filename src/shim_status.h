// The status codes and error messages shared by fat's C++ shims (src/track/shim.cpp over dlib,
// src/detect/centerface.cpp over OpenCV); the Rust side is src/shim_status.rs.
#pragma once

#include <cstddef>
#include <cstring>
#include <string>

extern "C" {

enum {
    FAT_OK = 0,
    FAT_ERR_IO = 1,
    FAT_ERR_FORMAT = 2,
    FAT_ERR_ARGUMENT = 3,
    FAT_ERR_OTHER = 4,
};

}  // extern "C"

// Copies `msg` into the caller's buffer of `len` bytes, truncated and NUL-terminated.
inline void put_message(char* buf, size_t len, const std::string& msg) {
    if (buf == nullptr || len == 0) return;
    size_t n = msg.size() < len - 1 ? msg.size() : len - 1;
    std::memcpy(buf, msg.data(), n);
    buf[n] = '\0';
}
