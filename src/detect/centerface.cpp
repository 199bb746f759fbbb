// A small C interface to OpenCV's DNN module for `fat::detect`: runs the CenterFace network
// (`centerface.onnx`) on an 8-bit image that the caller has already scaled to the network's input size,
// and copies its four output maps out. Decoding the maps into boxes is done on the Rust side.
//
// No C++ exception crosses this interface: every function catches everything and returns a status
// (0 = success), writing the exception's message into the caller's buffer.
//
// OpenCV 4.6 computes wrong outputs when one `cv::dnn::Net` is run on a second input shape (measured:
// heatmap peaks of 1.0 everywhere and box sizes of 1e30 after the shape changed), so the shim keeps the
// model's bytes and builds a fresh network whenever the input shape differs from the last one (16 ms).

#include <cstdint>
#include <cstring>
#include <exception>
#include <fstream>
#include <memory>
#include <iterator>
#include <string>
#include <vector>

#include "../shim_status.h"

#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>

struct fat_centerface {
    std::vector<unsigned char> model;
    cv::dnn::Net net;
    int width = 0;
    int height = 0;
    std::vector<cv::String> outputs;
};

namespace {

// The network's outputs as deface names them: heatmap (1 channel), scale (2: log height, log width),
// offset (2: y, x) and landmarks (10: y, x for each of 5 points), all at a quarter of the input size.
const char* const OUTPUTS[4] = {"537", "538", "539", "540"};
const int CHANNELS[4] = {1, 2, 2, 10};

cv::dnn::Net build(const std::vector<unsigned char>& model) {
    cv::dnn::Net net = cv::dnn::readNetFromONNX(reinterpret_cast<const char*>(model.data()),
                                                model.size());
    net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
    return net;
}

}  // namespace

extern "C" {

// Loads the model. OpenCV's own worker threads are set to one (a process-wide setting): the pipeline
// runs its stages on threads of its own.
int fat_centerface_new(const char* path, fat_centerface** out, char* err, size_t err_len) {
    const char* cannot = "OpenCV cannot read it: ";
    return fat_guarded_with<cv::Exception>(cannot, FAT_ERR_FORMAT, err, err_len, [&]() -> int {
        *out = nullptr;
        cv::setNumThreads(1);
        std::ifstream in(path, std::ios::binary);
        if (!in) {
            put_message(err, err_len, "cannot open the file");
            return FAT_ERR_IO;
        }
        auto cf = std::make_unique<fat_centerface>();
        cf->model.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
        cf->net = build(cf->model);
        std::vector<cv::String> have = cf->net.getUnconnectedOutLayersNames();
        for (const char* name : OUTPUTS) {
            bool found = false;
            for (const auto& h : have) found = found || h == name;
            if (!found) {
                put_message(err, err_len,
                            std::string("not the CenterFace network (no output named ") +
                                name + ")");
                return FAT_ERR_FORMAT;
            }
            cf->outputs.emplace_back(name);
        }
        *out = cf.release();
        return FAT_OK;
    });
}

void fat_centerface_free(fat_centerface* cf) { delete cf; }

// Runs the network on `channels` (1 or 3) planes of `width` x `height` samples (`stride` bytes
// between rows, planes `plane_stride` bytes apart); one plane is replicated into the network's three
// colour channels. Both sizes must be multiples of 32. Writes the 15 output channels, each
// (height / 4) x (width / 4) floats, one after the other in the order heatmap, scale, offset,
// landmarks, into `out` (room for `cap` floats).
int fat_centerface_run(fat_centerface* cf, const unsigned char* data, long width, long height,
                       long stride, long plane_stride, int channels, float* out, size_t cap,
                       char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        if (data == nullptr || width <= 0 || height <= 0 || width % 32 != 0 ||
            height % 32 != 0 || stride < width || (channels != 1 && channels != 3) ||
            (channels == 3 && plane_stride < stride * height)) {
            put_message(err, err_len, "invalid image (sizes must be positive multiples of 32)");
            return FAT_ERR_ARGUMENT;
        }
        const size_t cells = static_cast<size_t>(width / 4) * static_cast<size_t>(height / 4);
        if (cap < 15 * cells) {
            put_message(err, err_len, "output buffer too small");
            return FAT_ERR_ARGUMENT;
        }
        if (width != cf->width || height != cf->height) {
            if (cf->width != 0) cf->net = build(cf->model);
            cf->width = static_cast<int>(width);
            cf->height = static_cast<int>(height);
        }
        int dims[4] = {1, 3, static_cast<int>(height), static_cast<int>(width)};
        cv::Mat blob(4, dims, CV_32F);
        float* dst = blob.ptr<float>();
        const size_t plane = static_cast<size_t>(width) * static_cast<size_t>(height);
        for (int c = 0; c < 3; ++c) {
            const unsigned char* src = data + (channels == 3 ? c * plane_stride : 0);
            for (long y = 0; y < height; ++y) {
                const unsigned char* row = src + y * stride;
                float* d = dst + c * plane + y * width;
                for (long x = 0; x < width; ++x) d[x] = static_cast<float>(row[x]);
            }
        }
        cf->net.setInput(blob);
        std::vector<cv::Mat> maps;
        cf->net.forward(maps, cf->outputs);
        size_t at = 0;
        for (int i = 0; i < 4; ++i) {
            const cv::Mat& m = maps[i];
            if (m.dims != 4 || m.size[1] != CHANNELS[i] || m.size[2] != height / 4 ||
                m.size[3] != width / 4 || m.type() != CV_32F || !m.isContinuous()) {
                put_message(err, err_len,
                            std::string("output ") + OUTPUTS[i] + " has an unexpected shape");
                return FAT_ERR_FORMAT;
            }
            std::memcpy(out + at, m.ptr<float>(), CHANNELS[i] * cells * sizeof(float));
            at += CHANNELS[i] * cells;
        }
        return FAT_OK;
    });
}

}  // extern "C"
