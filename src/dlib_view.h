// A read-only view of a packed image buffer in dlib's generic image interface, shared by the dlib
// shims (src/track/shim.cpp: grey; src/audit/facerec.cpp: RGB).
#pragma once

#include <dlib/image_processing/generic_image.h>

namespace fat_dlib {

template <class Pixel>
struct packed_view {
    const unsigned char* data;
    long width;
    long height;
    long stride;
};

// Found by argument-dependent lookup.
template <class Pixel>
inline long num_rows(const packed_view<Pixel>& img) { return img.height; }
template <class Pixel>
inline long num_columns(const packed_view<Pixel>& img) { return img.width; }
template <class Pixel>
inline long width_step(const packed_view<Pixel>& img) { return img.stride; }
template <class Pixel>
inline const void* image_data(const packed_view<Pixel>& img) { return img.data; }
// dlib's interface requires the non-const form; nothing here writes through it.
template <class Pixel>
inline void* image_data(packed_view<Pixel>& img) { return const_cast<unsigned char*>(img.data); }

}  // namespace fat_dlib

namespace dlib {
template <class Pixel>
struct image_traits<fat_dlib::packed_view<Pixel>> {
    typedef Pixel pixel_type;
};
}  // namespace dlib
