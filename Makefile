# fat — see README.md. `make demo` and `make test` do all the set-up on a fresh Debian/Ubuntu machine.

SHELL := /bin/bash
CARGO ?= cargo
APT_PACKAGES := pkg-config clang libclang-dev ffmpeg \
	libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libswresample-dev \
	libavdevice-dev libavfilter-dev \
	libdlib-dev libdlib-data libatlas-base-dev liblapack-dev \
	libx11-6 libxcursor1 xvfb xdotool
DEMO_DIR := target/demo

.PHONY: deps build demo test bench clean-demo

# Installs the system packages that are missing (needs root or sudo; skipped when all are present).
deps:
	@missing=""; for p in $(APT_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
		echo "installing:$$missing"; \
		SUDO=""; [ "$$(id -u)" != 0 ] && SUDO=sudo; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

build: deps
	$(CARGO) build --release

# De-identifies the embedded sample clip with the embedded sample target.
demo: build
	@mkdir -p $(DEMO_DIR)
	./target/release/fat target --image samples/target.png --landmarks samples/target.pts -o $(DEMO_DIR)/target.fatt
	./target/release/fat deidentify samples/clip.mp4 --landmarks samples/clip.csv --target $(DEMO_DIR)/target.fatt \
		-o $(DEMO_DIR)/clip.deid.mp4 --side-by-side $(DEMO_DIR)/side_by_side.png --report $(DEMO_DIR)/report.json
	./target/release/fat deidentify samples/clip.mp4 --target $(DEMO_DIR)/target.fatt -o $(DEMO_DIR)/clip.tracked.deid.mp4
	@echo
	@echo "demo: de-identified clip:   $(DEMO_DIR)/clip.deid.mp4"
	@echo "demo: the same, landmarks tracked built in (no landmark file): $(DEMO_DIR)/clip.tracked.deid.mp4"
	@echo "demo: source | output PNG:  $(DEMO_DIR)/side_by_side.png"
	@echo "demo: run report (JSON):    $(DEMO_DIR)/report.json"

test: deps
	$(CARGO) test --release
	$(CARGO) bench --no-run --features bench

bench: deps
	$(CARGO) bench --features bench
