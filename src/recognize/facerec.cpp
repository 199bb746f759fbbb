// A small C interface to dlib's face recognition network for `fat::recognize`: the ResNet of dlib's
// `dnn_face_recognition_ex.cpp` (`dlib_face_recognition_resnet_model_v1.dat`), run on the 150x150
// face chip that dlib's own `get_face_chip_details(shape, 150, 0.25)` cuts out of a packed RGB
// buffer around a 68-point face. It returns the face's 128-value embedding: faces of the same person
// are less than 0.6 apart (dlib's threshold).
//
// No C++ exception crosses this interface: every function catches everything and returns a status
// (0 = success), writing the exception's message into the caller's buffer.

#include <cstdint>
#include <cstring>
#include <exception>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "../shim_status.h"

#include <dlib/dnn.h>
#include <dlib/image_processing.h>
#include <dlib/image_transforms.h>

#include "../dlib_view.h"

namespace fat_facerec_shim {

// The network definition of dlib's dnn_face_recognition_ex.cpp (must match the file's layers).
using namespace dlib;

template <template <int, template <typename> class, int, typename> class block, int N,
          template <typename> class BN, typename SUBNET>
using residual = add_prev1<block<N, BN, 1, tag1<SUBNET>>>;

template <template <int, template <typename> class, int, typename> class block, int N,
          template <typename> class BN, typename SUBNET>
using residual_down = add_prev2<avg_pool<2, 2, 2, 2, skip1<tag2<block<N, BN, 2, tag1<SUBNET>>>>>>;

template <int N, template <typename> class BN, int stride, typename SUBNET>
using block = BN<con<N, 3, 3, 1, 1, relu<BN<con<N, 3, 3, stride, stride, SUBNET>>>>>;

template <int N, typename SUBNET>
using ares = relu<residual<block, N, affine, SUBNET>>;
template <int N, typename SUBNET>
using ares_down = relu<residual_down<block, N, affine, SUBNET>>;

template <typename SUBNET>
using alevel0 = ares_down<256, SUBNET>;
template <typename SUBNET>
using alevel1 = ares<256, ares<256, ares_down<256, SUBNET>>>;
template <typename SUBNET>
using alevel2 = ares<128, ares<128, ares_down<128, SUBNET>>>;
template <typename SUBNET>
using alevel3 = ares<64, ares<64, ares<64, ares_down<64, SUBNET>>>>;
template <typename SUBNET>
using alevel4 = ares<32, ares<32, ares<32, SUBNET>>>;

using anet_type = loss_metric<fc_no_bias<
    128, avg_pool_everything<alevel0<alevel1<alevel2<alevel3<alevel4<max_pool<
             3, 3, 2, 2, relu<affine<con<32, 7, 7, 2, 2, input_rgb_image_sized<150>>>>>>>>>>>>>;

}  // namespace fat_facerec_shim

struct fat_facerec {
    fat_facerec_shim::anet_type net;
};

extern "C" {

int fat_facerec_load(const char* path, fat_facerec** out, char* err, size_t err_len) {
    const char* not_one = "not dlib's face recognition network: ";
    return fat_guarded_with<dlib::serialization_error>(not_one, FAT_ERR_FORMAT, err, err_len, [&]() -> int {
        *out = nullptr;
        std::ifstream in(path, std::ios::binary);
        if (!in) {
            put_message(err, err_len, "cannot open the file");
            return FAT_ERR_IO;
        }
        auto model = std::make_unique<fat_facerec>();
        dlib::deserialize(model->net, in);
        *out = model.release();
        return FAT_OK;
    });
}

// A copy of a loaded network (each thread runs its own: a forward pass writes into the layers).
int fat_facerec_clone(const fat_facerec* model, fat_facerec** out, char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        *out = nullptr;
        *out = new fat_facerec(*model);
        return FAT_OK;
    });
}

void fat_facerec_free(fat_facerec* model) { delete model; }

// Cuts the 150x150 chip of each of `count` faces (68 points each, x0 y0 x1 y1 ..., in pixels of the
// RGB buffer) out of the image and writes their 128-value embeddings, face after face, into `out`
// (room for 128 * count floats); `chips`, when not null, receives each chip as packed RGB
// (150 * 150 * 3 bytes per face).
int fat_facerec_embed(fat_facerec* model, const unsigned char* data, long width, long height,
                      long stride, const double* points, size_t count, float* out,
                      unsigned char* chips, char* err, size_t err_len) {
    return fat_guarded(err, err_len, [&]() -> int {
        if (data == nullptr || width <= 0 || height <= 0 || stride < 3 * width) {
            put_message(err, err_len, "invalid image");
            return FAT_ERR_ARGUMENT;
        }
        fat_dlib::packed_view<dlib::rgb_pixel> img{data, width, height, stride};
        std::vector<dlib::matrix<dlib::rgb_pixel>> faces(count);
        for (size_t f = 0; f < count; ++f) {
            std::vector<dlib::point> parts(68);
            for (size_t i = 0; i < 68; ++i) {
                const double* p = points + f * 136 + 2 * i;
                parts[i] = dlib::point(static_cast<long>(std::lround(p[0])),
                                       static_cast<long>(std::lround(p[1])));
            }
            dlib::rectangle box;
            for (const dlib::point& q : parts) box += q;
            dlib::full_object_detection shape(box, parts);
            dlib::extract_image_chip(img, dlib::get_face_chip_details(shape, 150, 0.25), faces[f]);
            if (chips != nullptr) {
                unsigned char* c = chips + f * 150 * 150 * 3;
                for (long r = 0; r < 150; ++r) {
                    for (long k = 0; k < 150; ++k) {
                        const dlib::rgb_pixel& px = faces[f](r, k);
                        c[(r * 150 + k) * 3] = px.red;
                        c[(r * 150 + k) * 3 + 1] = px.green;
                        c[(r * 150 + k) * 3 + 2] = px.blue;
                    }
                }
            }
        }
        if (count == 0) return FAT_OK;
        std::vector<dlib::matrix<float, 0, 1>> found = model->net(faces);
        for (size_t f = 0; f < count; ++f) {
            if (found[f].size() != 128) {
                put_message(err, err_len, "the network gave " + std::to_string(found[f].size()) +
                                              " values, expected 128");
                return FAT_ERR_FORMAT;
            }
            for (long i = 0; i < 128; ++i) out[f * 128 + i] = found[f](i);
        }
        return FAT_OK;
    });
}

}  // extern "C"
