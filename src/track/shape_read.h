// Reads a serialized dlib::shape_predictor (the `.dat` file) from memory: the same format and the same
// values as dlib::deserialize, some ten times faster. dlib reads each packed integer and float through
// std::streambuf calls, which made loading the 100 MB 68-point model the largest part of a short
// run's start-up (about a second a process).
//
// The format (dlib/serialize.h, dlib/image_processing/shape_predictor.h):
//   - a packed integer: a control byte (0x80 = negative, low four bits = byte count 1..8), then that
//     many bytes, least significant first;
//   - a float: its mantissa (int64) and exponent (int16) as packed integers, the value
//     ldexp((float)mantissa, exponent), or an infinity or NaN for the exponents 32000..32002;
//   - a std::vector: its size (unsigned long), then the elements; a column matrix: rows and columns
//     (long, negated in dlib's newer format), then the elements;
//   - the predictor: version (1), initial shape, forests (a vector of cascades, each a vector of trees,
//     each its splits {idx1, idx2, thresh} and leaf values), anchor indices, deltas {x, y}.
// Anything else (dlib's old text floats, a version other than 1) is `unsupported`: the caller then
// uses dlib's own reader, which knows every variant.
//
// The predictor's members are private; dlib gives no constructor that takes them. An explicit
// template instantiation may name private members (C++ [temp.spec]), which is how `member()` reaches
// them without changing dlib.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <dlib/image_processing.h>

namespace fat_shape_read {

template <typename Tag, typename Tag::type Member>
struct access {
    friend typename Tag::type member(Tag) { return Member; }
};

struct initial_shape_tag {
    using type = dlib::matrix<float, 0, 1> dlib::shape_predictor::*;
    friend type member(initial_shape_tag);
};
struct forests_tag {
    using type = std::vector<std::vector<dlib::impl::regression_tree>> dlib::shape_predictor::*;
    friend type member(forests_tag);
};
struct anchor_idx_tag {
    using type = std::vector<std::vector<unsigned long>> dlib::shape_predictor::*;
    friend type member(anchor_idx_tag);
};
struct deltas_tag {
    using type = std::vector<std::vector<dlib::vector<float, 2>>> dlib::shape_predictor::*;
    friend type member(deltas_tag);
};

template struct access<initial_shape_tag, &dlib::shape_predictor::initial_shape>;
template struct access<forests_tag, &dlib::shape_predictor::forests>;
template struct access<anchor_idx_tag, &dlib::shape_predictor::anchor_idx>;
template struct access<deltas_tag, &dlib::shape_predictor::deltas>;

// The predictor's initial (mean) shape.
inline const dlib::matrix<float, 0, 1>& initial_shape(const dlib::shape_predictor& sp) {
    return sp.*member(initial_shape_tag());
}

enum class outcome { ok, unsupported, malformed };

// A cursor over the file's bytes; the first problem met is kept and every later read returns zero.
class reader {
public:
    reader(const unsigned char* begin, const unsigned char* end) : p_(begin), end_(end) {}

    outcome status() const { return status_; }
    const std::string& problem() const { return problem_; }

    void fail(outcome o, const char* what) {
        if (status_ == outcome::ok) {
            status_ = o;
            problem_ = what;
        }
        p_ = end_;
    }

    // The magnitude of a packed integer of at most `max_bytes` bytes, with its sign.
    uint64_t packed(size_t max_bytes, bool allow_negative, bool& negative) {
        negative = false;
        if (p_ >= end_) {
            fail(outcome::malformed, "the file ends early");
            return 0;
        }
        unsigned char control = *p_++;
        negative = (control & 0x80) != 0;
        size_t size = control & 0x0F;
        if ((negative && !allow_negative) || size == 0 || size > max_bytes ||
            (control & 0x70) != 0) {
            fail(outcome::malformed, "a malformed integer");
            return 0;
        }
        if (static_cast<size_t>(end_ - p_) < size) {
            fail(outcome::malformed, "the file ends early");
            return 0;
        }
        uint64_t v = 0;
        for (size_t i = size; i-- > 0;) v = (v << 8) | p_[i];
        p_ += size;
        return v;
    }

    template <typename T>
    T signed_int() {
        bool negative = false;
        uint64_t v = packed(sizeof(T), true, negative);
        T item = static_cast<T>(v);
        return negative ? static_cast<T>(-item) : item;
    }

    template <typename T>
    T unsigned_int() {
        bool negative = false;
        return static_cast<T>(packed(sizeof(T), false, negative));
    }

    float real() {
        if (p_ < end_ && (*p_ & 0x70) != 0) {
            // dlib's older text format for floats.
            fail(outcome::unsupported, "floats in dlib's text format");
            return 0;
        }
        int64_t mantissa = signed_int<int64_t>();
        int16_t exponent = signed_int<int16_t>();
        if (exponent >= -1022 && exponent <= 1023) {
            // ldexp's value without its call (most of the reading time): the float times a power
            // of two is exact in a double (the float has 24 bits), and the conversion to float then
            // rounds once, as ldexp does.
            uint64_t bits = static_cast<uint64_t>(exponent + 1023) << 52;
            double scale;
            std::memcpy(&scale, &bits, sizeof scale);
            return static_cast<float>(static_cast<double>(static_cast<float>(mantissa)) * scale);
        }
        if (exponent < 32000) return std::ldexp(static_cast<float>(mantissa), exponent);
        if (exponent == 32000) return std::numeric_limits<float>::infinity();
        if (exponent == 32001) return -std::numeric_limits<float>::infinity();
        return std::numeric_limits<float>::quiet_NaN();
    }

    // A vector's size, refused when more elements than bytes remain (each takes at least one).
    size_t count() {
        unsigned long n = unsigned_int<unsigned long>();
        if (n > static_cast<unsigned long>(end_ - p_)) {
            fail(outcome::malformed, "a size past the end of the file");
            return 0;
        }
        return n;
    }

    void column(dlib::matrix<float, 0, 1>& m) {
        long nr = signed_int<long>();
        long nc = signed_int<long>();
        if (nr < 0 || nc < 0) {
            nr = -nr;
            nc = -nc;
        }
        if (nc != 1) {
            fail(outcome::malformed, "a matrix that is not a column");
            return;
        }
        if (nr > end_ - p_) {
            fail(outcome::malformed, "a size past the end of the file");
            return;
        }
        m.set_size(nr, 1);
        for (long r = 0; r < nr; ++r) m(r) = real();
    }

private:
    const unsigned char* p_;
    const unsigned char* end_;
    outcome status_ = outcome::ok;
    std::string problem_;
};

inline void read_tree(reader& in, dlib::impl::regression_tree& tree) {
    tree.splits.resize(in.count());
    for (auto& s : tree.splits) {
        s.idx1 = in.unsigned_int<unsigned long>();
        s.idx2 = in.unsigned_int<unsigned long>();
        s.thresh = in.real();
    }
    tree.leaf_values.resize(in.count());
    for (auto& leaf : tree.leaf_values) in.column(leaf);
}

// Checks what the predictor's evaluation takes for granted (dlib does not check it on load): every
// split reads a feature pixel its cascade has, every leaf moves every point, each tree is full, and
// the anchors name points of the shape.
inline bool consistent(const dlib::shape_predictor& sp, std::string& problem) {
    const auto& initial = sp.*member(initial_shape_tag());
    const auto& forests = sp.*member(forests_tag());
    const auto& anchors = sp.*member(anchor_idx_tag());
    const auto& deltas = sp.*member(deltas_tag());
    const unsigned long parts = initial.size() / 2;
    if (initial.size() == 0 || initial.size() % 2 != 0) {
        problem = "an empty or odd initial shape";
        return false;
    }
    if (anchors.size() != forests.size() || deltas.size() != forests.size()) {
        problem = "cascades of different lengths";
        return false;
    }
    for (size_t c = 0; c < forests.size(); ++c) {
        const unsigned long pixels = anchors[c].size();
        if (deltas[c].size() != pixels) {
            problem = "anchors and deltas of different lengths";
            return false;
        }
        for (unsigned long a : anchors[c]) {
            if (a >= parts) {
                problem = "an anchor past the shape's points";
                return false;
            }
        }
        for (const auto& tree : forests[c]) {
            if (tree.leaf_values.size() != tree.splits.size() + 1) {
                problem = "a tree whose leaves do not match its splits";
                return false;
            }
            for (const auto& s : tree.splits) {
                if (s.idx1 >= pixels || s.idx2 >= pixels) {
                    problem = "a split past its cascade's feature pixels";
                    return false;
                }
            }
            for (const auto& leaf : tree.leaf_values) {
                if (leaf.size() != initial.size()) {
                    problem = "a leaf of another size than the shape";
                    return false;
                }
            }
        }
    }
    return true;
}

// Reads the predictor in `[begin, end)` into `sp`; on anything but `ok`, `problem` says why.
inline outcome read(const unsigned char* begin, const unsigned char* end, dlib::shape_predictor& sp,
                    std::string& problem) {
    reader in(begin, end);
    int version = in.signed_int<int>();
    if (in.status() == outcome::ok && version != 1) {
        in.fail(outcome::unsupported, "a shape predictor version other than 1");
    }
    in.column(sp.*member(initial_shape_tag()));
    auto& forests = sp.*member(forests_tag());
    forests.resize(in.count());
    for (auto& cascade : forests) {
        cascade.resize(in.count());
        for (auto& tree : cascade) read_tree(in, tree);
    }
    auto& anchors = sp.*member(anchor_idx_tag());
    anchors.resize(in.count());
    for (auto& a : anchors) {
        a.resize(in.count());
        for (auto& i : a) i = in.unsigned_int<unsigned long>();
    }
    auto& deltas = sp.*member(deltas_tag());
    deltas.resize(in.count());
    for (auto& d : deltas) {
        d.resize(in.count());
        for (auto& v : d) {
            v.x() = in.real();
            v.y() = in.real();
        }
    }
    if (in.status() != outcome::ok) {
        problem = in.problem();
        return in.status();
    }
    if (!consistent(sp, problem)) return outcome::malformed;
    return outcome::ok;
}

// Whether two predictors hold the same values, bit for bit (for the test against dlib's reader).
inline bool same(const dlib::shape_predictor& a, const dlib::shape_predictor& b) {
    auto bits = [](float x) {
        uint32_t u;
        std::memcpy(&u, &x, sizeof u);
        return u;
    };
    auto same_column = [&](const dlib::matrix<float, 0, 1>& x, const dlib::matrix<float, 0, 1>& y) {
        if (x.size() != y.size()) return false;
        for (long i = 0; i < x.size(); ++i)
            if (bits(x(i)) != bits(y(i))) return false;
        return true;
    };
    if (!same_column(a.*member(initial_shape_tag()), b.*member(initial_shape_tag()))) return false;
    const auto& fa = a.*member(forests_tag());
    const auto& fb = b.*member(forests_tag());
    if (fa.size() != fb.size()) return false;
    for (size_t c = 0; c < fa.size(); ++c) {
        if (fa[c].size() != fb[c].size()) return false;
        for (size_t t = 0; t < fa[c].size(); ++t) {
            const auto &x = fa[c][t], &y = fb[c][t];
            if (x.splits.size() != y.splits.size() || x.leaf_values.size() != y.leaf_values.size())
                return false;
            for (size_t s = 0; s < x.splits.size(); ++s) {
                if (x.splits[s].idx1 != y.splits[s].idx1 || x.splits[s].idx2 != y.splits[s].idx2 ||
                    bits(x.splits[s].thresh) != bits(y.splits[s].thresh))
                    return false;
            }
            for (size_t l = 0; l < x.leaf_values.size(); ++l)
                if (!same_column(x.leaf_values[l], y.leaf_values[l])) return false;
        }
    }
    if (a.*member(anchor_idx_tag()) != b.*member(anchor_idx_tag())) return false;
    const auto& da = a.*member(deltas_tag());
    const auto& db = b.*member(deltas_tag());
    if (da.size() != db.size()) return false;
    for (size_t c = 0; c < da.size(); ++c) {
        if (da[c].size() != db[c].size()) return false;
        for (size_t i = 0; i < da[c].size(); ++i)
            if (bits(da[c][i].x()) != bits(db[c][i].x()) || bits(da[c][i].y()) != bits(db[c][i].y()))
                return false;
    }
    return true;
}

}  // namespace fat_shape_read
