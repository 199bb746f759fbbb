// Writes dlib's HOG frontal face detector, serialized without compression, to the file named by its
// argument. Built and run by build.rs; the shim (shim.cpp) embeds the file.
#include <fstream>

#include <dlib/image_processing/frontal_face_detector.h>

int main(int argc, char** argv) {
    if (argc != 2) return 2;
    try {
        dlib::frontal_face_detector det = dlib::get_frontal_face_detector();
        std::ofstream out(argv[1], std::ios::binary);
        dlib::serialize(det, out);
        return out ? 0 : 1;
    } catch (const std::exception&) {
        return 1;
    }
}
