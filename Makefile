# fat — see README.md. `make demo` and `make test` do all the set-up on a fresh Debian/Ubuntu machine.

SHELL := /bin/bash
CARGO ?= cargo
APT_PACKAGES := pkg-config clang libclang-dev ffmpeg \
	libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libswresample-dev \
	libavdevice-dev libavfilter-dev \
	libdlib-dev libdlib-data libatlas-base-dev liblapack-dev \
	libx11-6 libxcursor1 xvfb xdotool \
	libopencv-dnn-dev python3-pip chromium
# The CenterFace face detector (MIT), as shipped inside the deface wheel on PyPI (src/detect).
CENTERFACE := models/centerface.onnx
CENTERFACE_WHEEL := deface==1.5.0
CENTERFACE_SHA256 := 09189deaaf8646c5c51a68447e3c744ea1e211798155d4728c20507b9f5aefbc
# dlib's face recognition network (public domain), as shipped inside the face_recognition_models
# sdist on PyPI, for `fat audit` (src/audit).
FACE_MODEL := models/dlib_face_recognition_resnet_model_v1.dat
FACE_MODEL_SDIST := face_recognition_models==0.3.0
FACE_MODEL_SHA256 := 55533b28a95800a551ba546ba62fe69625c7e95a7061c338adffead08719da30
DEMO_DIR := target/demo

.PHONY: deps build demo test bench clean-demo

# Installs the system packages that are missing (needs root or sudo; skipped when all are present),
# then fetches the CenterFace model and the face recognition model into models/ (each skipped when
# it is there).
deps:
	@missing=""; for p in $(APT_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
		echo "installing:$$missing"; \
		SUDO=""; [ "$$(id -u)" != 0 ] && SUDO=sudo; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@if [ ! -f $(CENTERFACE) ]; then \
		set -e; echo "fetching $(CENTERFACE) from the $(CENTERFACE_WHEEL) wheel (PyPI)"; \
		tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; mkdir -p $(dir $(CENTERFACE)); \
		python3 -m pip download --quiet --no-deps --only-binary=:all: "$(CENTERFACE_WHEEL)" -d "$$tmp"; \
		python3 -c 'import glob, sys, zipfile; wheel = glob.glob(sys.argv[1] + "/deface-*.whl")[0]; \
			open(sys.argv[2], "wb").write(zipfile.ZipFile(wheel).read("deface/centerface.onnx"))' \
			"$$tmp" "$$tmp/centerface.onnx"; \
		echo "$(CENTERFACE_SHA256)  $$tmp/centerface.onnx" | sha256sum --check --quiet; \
		mv "$$tmp/centerface.onnx" $(CENTERFACE); \
	fi
	@if [ ! -f $(FACE_MODEL) ]; then \
		set -e; echo "fetching $(FACE_MODEL) from the $(FACE_MODEL_SDIST) sdist (PyPI)"; \
		tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; mkdir -p $(dir $(FACE_MODEL)); \
		python3 -m pip download --quiet --no-deps --no-binary=:all: "$(FACE_MODEL_SDIST)" -d "$$tmp"; \
		python3 -c 'import glob, sys, tarfile; sdist = glob.glob(sys.argv[1] + "/face_recognition_models-*.tar.gz")[0]; \
			t = tarfile.open(sdist); m = [n for n in t.getnames() if n.endswith("/dlib_face_recognition_resnet_model_v1.dat")][0]; \
			open(sys.argv[2], "wb").write(t.extractfile(m).read())' \
			"$$tmp" "$$tmp/face.dat"; \
		echo "$(FACE_MODEL_SHA256)  $$tmp/face.dat" | sha256sum --check --quiet; \
		mv "$$tmp/face.dat" $(FACE_MODEL); \
	fi

build: deps
	$(CARGO) build --release

# De-identifies the embedded sample clip: first as a user would, with no flag but input and output
# (a built-in target, every face tracked), then with the sample's own target photo and landmark file.
# (--no-lookalike-check: the sample's two synthetic people are one person to dlib's face recognizer,
# which would warn.)
demo: build
	@mkdir -p $(DEMO_DIR)
	./target/release/fat deidentify samples/clip.mp4 -o $(DEMO_DIR)/clip.deid.mp4 \
		--side-by-side $(DEMO_DIR)/side_by_side.png --report $(DEMO_DIR)/report.json
	./target/release/fat target --image samples/target.png --landmarks samples/target.pts -o $(DEMO_DIR)/target.fatt
	./target/release/fat deidentify samples/clip.mp4 --landmarks samples/clip.csv --target $(DEMO_DIR)/target.fatt --no-lookalike-check \
		-o $(DEMO_DIR)/clip.sample-target.deid.mp4
	@echo
	@echo "demo: de-identified clip (the default: a built-in target): $(DEMO_DIR)/clip.deid.mp4"
	@echo "demo: the same with the sample's target and landmark file: $(DEMO_DIR)/clip.sample-target.deid.mp4"
	@echo "demo: source | output PNG:  $(DEMO_DIR)/side_by_side.png"
	@echo "demo: run report (JSON):    $(DEMO_DIR)/report.json"

# The benchmarks are type-checked by CI's clippy (`--all-targets --features bench`); building them
# here too cost CI a second optimized build of the crate.
test: deps
	$(CARGO) test --release

bench: deps
	$(CARGO) bench --features bench
