// A small C interface to the parts of dlib that `fat::track` uses: the HOG frontal face detector and
// the 68-point shape predictor, on 8-bit grayscale buffers passed in place (no copy into a dlib image).
//
// No C++ exception crosses this interface: every function catches everything and returns a status
// (0 = success), writing the exception's message into the caller's buffer.

#include <cstdint>
#include <cstring>
#include <exception>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "../shim_status.h"

#include <dlib/image_processing.h>
#include <dlib/image_processing/frontal_face_detector.h>

#include "../dlib_view.h"
#include "shape_read.h"

struct fat_shape_model {
    dlib::shape_predictor predictor;
    // The predictor's starting shape: the training set's mean, in coordinates of the unit square that
    // the face rectangle maps to, x0 y0 x1 y1 ...
    std::vector<double> mean_shape;
};

struct fat_face_detector {
    dlib::frontal_face_detector detector;
};

extern "C" {

struct fat_rect {
    long left;
    long top;
    long right;
    long bottom;
    double score;
    int sub_detector;
};

}  // extern "C"

namespace {

// The detector, built once per process (a function-local static is initialized once, thread-safely;
// copies of a built one are cheap): from `serialized` (dlib's detector serialized uncompressed at build
// time, see build.rs), or, when that is empty or unreadable, from the compressed copy compiled into
// dlib, whose decompression takes most of a second.
dlib::frontal_face_detector read_detector(const unsigned char* serialized, size_t len) {
    if (len > 0) {
        try {
            std::istringstream in(std::string(reinterpret_cast<const char*>(serialized), len));
            dlib::frontal_face_detector det;
            dlib::deserialize(det, in);
            return det;
        } catch (...) {
        }
    }
    return dlib::get_frontal_face_detector();
}

const dlib::frontal_face_detector& prototype_detector(const unsigned char* serialized, size_t len) {
    static const dlib::frontal_face_detector det = read_detector(serialized, len);
    return det;
}

std::string serialization(const dlib::frontal_face_detector& det) {
    std::ostringstream out;
    dlib::serialize(det, out);
    return out.str();
}

bool valid_image(const unsigned char* data, long width, long height, long stride) {
    return data != nullptr && width > 0 && height > 0 && stride >= width;
}

}  // namespace

extern "C" {

// Loads a shape predictor: with fat's reader over the file's bytes (src/track/shape_read.h), or, when
// `dlib_reader` is set or fat's reader does not know the file's variant, with dlib's own.
int fat_shape_model_load(const char* path, int dlib_reader, fat_shape_model** out, char* err,
                         size_t err_len) {
    const char* not_one = "not a dlib shape predictor: ";
    return fat_guarded_with<dlib::serialization_error>(not_one, FAT_ERR_FORMAT, err, err_len, [&]() -> int {
        *out = nullptr;
        std::ifstream file(path, std::ios::binary | std::ios::ate);
        if (!file) {
            put_message(err, err_len, "cannot open the file");
            return FAT_ERR_IO;
        }
        auto model = std::make_unique<fat_shape_model>();
        std::string problem;
        bool read = false;
        if (!dlib_reader) {
            std::vector<unsigned char> bytes(static_cast<size_t>(file.tellg()));
            file.seekg(0);
            if (!file.read(reinterpret_cast<char*>(bytes.data()), bytes.size())) {
                put_message(err, err_len, "cannot read the file");
                return FAT_ERR_IO;
            }
            read = fat_shape_read::read(bytes.data(), bytes.data() + bytes.size(),
                                        model->predictor, problem) == fat_shape_read::outcome::ok;
            if (!read) model = std::make_unique<fat_shape_model>();
        }
        if (!read) {
            // dlib's reader, which knows every variant of the format and words its own errors.
            file.seekg(0);
            int version = 0;
            dlib::deserialize(version, file);
            if (version != 1) {
                put_message(err, err_len, "not a dlib shape predictor (version " +
                                              std::to_string(version) + ", expected 1)");
                return FAT_ERR_FORMAT;
            }
            file.seekg(0);
            dlib::deserialize(model->predictor, file);
        }
        if (!fat_shape_read::consistent(model->predictor, problem)) {
            put_message(err, err_len, "not a usable shape predictor: " + problem);
            return FAT_ERR_FORMAT;
        }
        const auto& initial = fat_shape_read::initial_shape(model->predictor);
        model->mean_shape.assign(initial.begin(), initial.end());
        *out = model.release();
        return FAT_OK;
    });
}

// Whether two loaded predictors hold the same values, bit for bit.
int fat_shape_model_same(const fat_shape_model* a, const fat_shape_model* b) {
    return fat_shape_read::same(a->predictor, b->predictor) && a->mean_shape == b->mean_shape;
}

void fat_shape_model_free(fat_shape_model* model) { delete model; }

size_t fat_shape_model_parts(const fat_shape_model* model) {
    return model->predictor.num_parts();
}

// Copies the mean shape (2 * parts values) into `out`; returns the number of values written.
size_t fat_shape_model_mean(const fat_shape_model* model, double* out, size_t cap) {
    size_t n = model->mean_shape.size() < cap ? model->mean_shape.size() : cap;
    std::memcpy(out, model->mean_shape.data(), n * sizeof(double));
    return n;
}

// Runs the predictor on `rect` (left, top, right, bottom, inclusive, may extend past the image);
// writes 2 * parts values (x0 y0 x1 y1 ...) into `out`.
int fat_shape_model_fit(const fat_shape_model* model, const unsigned char* data, long width,
                        long height, long stride, long left, long top, long right, long bottom,
                        double* out, size_t cap, char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        if (!valid_image(data, width, height, stride) || right <= left || bottom <= top) {
            put_message(err, err_len, "invalid image or rectangle");
            return FAT_ERR_ARGUMENT;
        }
        size_t parts = model->predictor.num_parts();
        if (cap < 2 * parts) {
            put_message(err, err_len, "output buffer too small");
            return FAT_ERR_ARGUMENT;
        }
        fat_dlib::packed_view<unsigned char> img{data, width, height, stride};
        dlib::full_object_detection shape =
            model->predictor(img, dlib::rectangle(left, top, right, bottom));
        for (size_t i = 0; i < parts; ++i) {
            out[2 * i] = shape.part(i).x();
            out[2 * i + 1] = shape.part(i).y();
        }
        return FAT_OK;
    });
}

int fat_face_detector_new(const unsigned char* serialized, size_t len, fat_face_detector** out,
                          char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        *out = nullptr;
        auto det = new fat_face_detector();
        det->detector = prototype_detector(serialized, len);
        *out = det;
        return FAT_OK;
    });
}

// 1 when the detector read from `serialized` is dlib's own (the same serialization), 0 when not, -1
// when it cannot be read.
int fat_face_detector_is_dlibs(const unsigned char* serialized, size_t len) {
    try {
        std::istringstream in(std::string(reinterpret_cast<const char*>(serialized), len));
        dlib::frontal_face_detector det;
        dlib::deserialize(det, in);
        return serialization(det) == serialization(dlib::get_frontal_face_detector()) ? 1 : 0;
    } catch (...) {
        return -1;
    }
}

void fat_face_detector_free(fat_face_detector* det) { delete det; }

// Detects faces (of about 80x80 pixels and up) with scores above `adjust_threshold` (0 is dlib's
// default). Writes at most `cap` detections, strongest first, and their total count into `*count`.
int fat_face_detector_detect(fat_face_detector* det, const unsigned char* data, long width,
                             long height, long stride, double adjust_threshold, fat_rect* out,
                             size_t cap, size_t* count, char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        *count = 0;
        if (!valid_image(data, width, height, stride)) {
            put_message(err, err_len, "invalid image");
            return FAT_ERR_ARGUMENT;
        }
        fat_dlib::packed_view<unsigned char> img{data, width, height, stride};
        std::vector<dlib::rect_detection> dets;
        det->detector(img, dets, adjust_threshold);
        std::sort(dets.begin(), dets.end(),
                  [](const dlib::rect_detection& a, const dlib::rect_detection& b) {
                      return a.detection_confidence > b.detection_confidence;
                  });
        *count = dets.size();
        for (size_t i = 0; i < dets.size() && i < cap; ++i) {
            out[i].left = dets[i].rect.left();
            out[i].top = dets[i].rect.top();
            out[i].right = dets[i].rect.right();
            out[i].bottom = dets[i].rect.bottom();
            out[i].score = dets[i].detection_confidence;
            out[i].sub_detector = static_cast<int>(dets[i].weight_index);
        }
        return FAT_OK;
    });
}

}  // extern "C"
