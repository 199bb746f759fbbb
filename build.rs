//! Compiles the C++ shims: over dlib (`src/track/shim.cpp`, Debian: `libdlib-dev`), over dlib's DNN
//! face recognizer (`src/recognize/facerec.cpp`, the same package) and over OpenCV's DNN module
//! (`src/detect/centerface.cpp`, Debian: `libopencv-dnn-dev`).
//!
//! dlib's detector and shape predictor are header templates instantiated in the shim, so the shim is
//! always optimized, also in debug builds: unoptimized, the detector is some 20 times slower.
//!
//! Only OpenCV's `dnn` and `core` libraries are linked. Debian's `libopencv-dnn-dev` ships no
//! `opencv4.pc` (only the `libopencv-dev` metapackage, which pulls in all of OpenCV, does), so when
//! pkg-config does not know `opencv4` the headers and libraries are taken from Debian's standard
//! places.

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=src/track/shim.cpp");
    println!("cargo:rerun-if-changed=src/track/shape_read.h");
    println!("cargo:rerun-if-changed=src/detect/centerface.cpp");
    println!("cargo:rerun-if-changed=src/recognize/facerec.cpp");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/shim_status.h");
    println!("cargo:rerun-if-changed=src/dlib_view.h");

    let dlib = match pkg_config::Config::new()
        .atleast_version("19.0")
        .probe("dlib-1")
    {
        Ok(lib) => lib,
        Err(e) => panic!(
            "fat needs dlib (pkg-config name dlib-1) for its landmark tracker: {e}\n\
             On Debian/Ubuntu: apt-get install libdlib-dev libdlib-data libatlas-base-dev liblapack-dev"
        ),
    };

    serialized_detector(&dlib);
    dlib_unit("src/track/shim.cpp", "fat_dlib_shim", &dlib.include_paths);
    // The face recognizer's network is a deep template type: its own unit, compiled once.
    dlib_unit(
        "src/recognize/facerec.cpp",
        "fat_facerec_shim",
        &dlib.include_paths,
    );

    let opencv_include = opencv();
    cc::Build::new()
        .cpp(true)
        .file("src/detect/centerface.cpp")
        .flag_if_supported("-std=c++14")
        .include(opencv_include)
        .opt_level(2)
        .debug(false)
        .compile("fat_centerface_shim");
    // After the shim, so that the linker resolves its symbols from these.
    println!("cargo:rustc-link-lib=opencv_dnn");
    println!("cargo:rustc-link-lib=opencv_core");
}

/// OpenCV's include directory; also emits the library search path.
fn opencv() -> PathBuf {
    let probed = pkg_config::Config::new()
        .atleast_version("4.0")
        .cargo_metadata(false)
        .probe("opencv4");
    if let Ok(lib) = probed {
        for dir in &lib.link_paths {
            println!("cargo:rustc-link-search=native={}", dir.display());
        }
        if let Some(dir) = lib
            .include_paths
            .iter()
            .find(|d| d.join("opencv2/dnn.hpp").is_file())
        {
            return dir.clone();
        }
    }
    let debian = Path::new("/usr/include/opencv4");
    if debian.join("opencv2/dnn.hpp").is_file() {
        return debian.to_path_buf();
    }
    panic!(
        "fat needs OpenCV's DNN module (4.x) for its face detector: no opencv4 in pkg-config and no \
         /usr/include/opencv4/opencv2/dnn.hpp\nOn Debian/Ubuntu: apt-get install libopencv-dnn-dev"
    );
}

/// dlib's HOG face detector, serialized without compression into `OUT_DIR/frontal_face_detector.dat`
/// by a small program built and run here (`src/track/serialize_detector.cpp`). dlib compiles its
/// detector in compressed (`get_frontal_face_detector`: 0.8 s of decompression in every process
/// that detects); `src/track/dlib.rs` embeds this copy instead, and the shim reads it in a millisecond. When the
/// program cannot be built or run, the file is empty and the shim decompresses dlib's copy as before.
fn serialized_detector(dlib: &pkg_config::Library) {
    println!("cargo:rerun-if-changed=src/track/serialize_detector.cpp");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    let dat = out.join("frontal_face_detector.dat");
    let exe = out.join("serialize_detector");
    let made = (|| -> Result<(), String> {
        let mut cmd = cc::Build::new()
            .cpp(true)
            .flag_if_supported("-std=c++14")
            .opt_level(1)
            .debug(false)
            .get_compiler()
            .to_command();
        cmd.arg("src/track/serialize_detector.cpp")
            .arg("-o")
            .arg(&exe);
        for dir in &dlib.include_paths {
            cmd.arg("-I").arg(dir);
        }
        for dir in &dlib.link_paths {
            cmd.arg("-L").arg(dir);
        }
        for file in &dlib.link_files {
            cmd.arg(file);
        }
        for lib in &dlib.libs {
            cmd.arg(format!("-l{lib}"));
        }
        let built = cmd.output().map_err(|e| format!("{cmd:?}: {e}"))?;
        if !built.status.success() {
            return Err(String::from_utf8_lossy(&built.stderr).into_owned());
        }
        let ran = std::process::Command::new(&exe)
            .arg(&dat)
            .output()
            .map_err(|e| format!("{}: {e}", exe.display()))?;
        if !ran.status.success() {
            return Err(String::from_utf8_lossy(&ran.stderr).into_owned());
        }
        Ok(())
    })();
    if let Err(e) = made {
        let first = e.lines().next().unwrap_or_default().to_string();
        println!(
            "cargo:warning=dlib's face detector is not embedded (each run decompresses it): {first}"
        );
        std::fs::write(&dat, b"").expect("OUT_DIR is writable");
    }
}

/// Compiles one C++ unit against dlib into the static library `name`. At -O3 (GCC vectorizes the
/// shape predictor's and HOG's inner loops; no fast-math, so the results are the same bit for bit):
/// the tracker's frame took 11.3-12.4 ms on `s01` against 14.7-14.9 ms at -O2 (docs/profile.md).
fn dlib_unit(file: &str, name: &str, include_paths: &[std::path::PathBuf]) {
    let mut build = cc::Build::new();
    build
        .cpp(true)
        .file(file)
        .flag_if_supported("-std=c++14")
        .flag_if_supported("-Wno-deprecated-copy")
        .flag_if_supported("-Wno-misleading-indentation")
        .opt_level(3)
        .debug(false)
        .warnings(false);
    for dir in include_paths {
        build.include(dir);
    }
    build.compile(name);
}
