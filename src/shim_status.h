// The status codes and error messages shared by fat's C++ shims (src/track/shim.cpp and
// src/audit/facerec.cpp over dlib, src/detect/centerface.cpp over OpenCV); the Rust side is
// src/shim_status.rs. No C++ exception crosses the interface: every entry point runs its body
// through `fat_guarded`.
#pragma once

#include <cstddef>
#include <cstring>
#include <exception>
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

// Runs `body` (which returns a status), turning any C++ exception into FAT_ERR_OTHER with its
// message in the caller's buffer.
template <class F>
int fat_guarded(char* err, size_t err_len, F&& body) {
    try {
        return body();
    } catch (const std::exception& e) {
        put_message(err, err_len, e.what());
        return FAT_ERR_OTHER;
    } catch (...) {
        put_message(err, err_len, "unknown C++ exception");
        return FAT_ERR_OTHER;
    }
}

// `fat_guarded`, with exceptions of type `Special` (a file the library cannot read) turned into
// `status` and their message after `prefix`.
template <class Special, class F>
int fat_guarded_with(const char* prefix, int status, char* err, size_t err_len, F&& body) {
    return fat_guarded(err, err_len, [&]() -> int {
        try {
            return body();
        } catch (const Special& e) {
            put_message(err, err_len, std::string(prefix) + e.what());
            return status;
        }
    });
}
