//! Compiles the C++ shim over dlib (`src/track/shim.cpp`) and links dlib (Debian: `libdlib-dev`).
//!
//! dlib's detector and shape predictor are header templates instantiated in the shim, so the shim is
//! always optimized, also in debug builds: unoptimized, the detector is some 20 times slower.

fn main() {
    println!("cargo:rerun-if-changed=src/track/shim.cpp");
    println!("cargo:rerun-if-changed=build.rs");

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

    let mut build = cc::Build::new();
    build
        .cpp(true)
        .file("src/track/shim.cpp")
        .flag_if_supported("-std=c++14")
        .flag_if_supported("-Wno-deprecated-copy")
        .flag_if_supported("-Wno-misleading-indentation")
        .opt_level(2)
        .debug(false)
        .warnings(false);
    for dir in &dlib.include_paths {
        build.include(dir);
    }
    build.compile("fat_dlib_shim");
}
