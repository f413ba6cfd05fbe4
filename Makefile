# SPDX-License-Identifier: GPL-3.0-or-later
# Entry points for a fresh Debian 12 machine: `make demo` and `make test`.
BUILD ?= build
JOBS ?= $(shell nproc)
PY := /usr/bin/python3
export PYTHONPATH := $(CURDIR)/$(BUILD)/python

.PHONY: all deps configure build test bench demo report sanitize fuzz addon clean bpy-env test-bpy test-cuda

all: build

deps:
	@bash scripts/install_deps.sh

$(BUILD)/CMakeCache.txt:
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=$(PY)

configure: deps $(BUILD)/CMakeCache.txt

build: configure
	cmake --build $(BUILD) -j $(JOBS)

# Every test, the release zip's included: it is built first (the self-contained wheel: its own
# portable CMake build in $(BUILD)/wheel, incremental like the main one).
test: build
	cmake --build $(BUILD) --target d2vr_addon_zip
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

bench: build
	$(PY) tests/bench/run_benchmarks.py --build $(BUILD) --out out/bench

demo: build
	$(PY) samples/demo.py --out out

# Error against run time (samples/report.py): CSV, JSON, log-log PNG plots and report.md in out/.
report: build
	$(PY) samples/report.py --out out

# The native suite (stability cases and the seeded property sweep included) under ASan + UBSan.
# alloc_dealloc_mismatch=0: Debian 12's libstdc++ (GCC 12) hands std::stable_sort's temporary
# buffer from nothrow operator new to a sized delete that ASan sees as free(); nothing of ours.
sanitize: deps
	cmake -S . -B build-sanitize -DCMAKE_BUILD_TYPE=RelWithDebInfo -DD2VR_SANITIZE=ON -DD2VR_BUILD_BENCH=OFF -DPython3_EXECUTABLE=$(PY)
	cmake --build build-sanitize -j $(JOBS) --target d2vr_tests
	cd build-sanitize && ASAN_OPTIONS=alloc_dealloc_mismatch=0 ctest --output-on-failure -L native -j $(JOBS)

# libFuzzer on the manifest parser and the frame readers (clang, ASan + UBSan), FUZZ_SECONDS each.
FUZZ_SECONDS ?= 120
fuzz: deps
	CC=clang CXX=clang++ cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DD2VR_FUZZ=ON -DD2VR_BUILD_BENCH=OFF -DPython3_EXECUTABLE=$(PY)
	cmake --build build-fuzz -j $(JOBS) --target manifest_fuzz frame_reader_fuzz
	FUZZ_SECONDS=$(FUZZ_SECONDS) bash tests/fuzz/run_fuzz.sh build-fuzz

# The optional GPU backend (DeviceRenderer's CUDA target, -DD2VR_CUDA=ON; needs nvcc) in its own
# build tree: its tests, then the pixel kernel's frames beside the CPU renderer's in one run.
# Without a GPU the CUDA tests and benchmarks say why and skip.
test-cuda: deps
	cmake -S . -B build-cuda -DCMAKE_BUILD_TYPE=Release -DD2VR_CUDA=ON -DPython3_EXECUTABLE=$(PY)
	cmake --build build-cuda -j $(JOBS) --target d2vr_tests render_bench
	build-cuda/tests/d2vr_tests --gtest_filter='DeviceRenderer.*'
	build-cuda/tests/bench/render_bench --benchmark_filter='BM_DeviceKernel|BM_D2vr(Iso|Dvr|Mip)/octree:1'

clean:
	rm -rf $(BUILD) build-sanitize build-fuzz build-cuda out

# The Blender add-on as an installable zip (Edit > Preferences > Add-ons > Install...).
addon: build
	cmake --build $(BUILD) --target d2vr_addon_zip

# Blender 4.5 and 5.0 as Python modules (pins in scripts/bpy_env.py): the venvs build/bpy/venv-4.5
# and venv-5.0 from wheels cached in build/bpy/wheels, then the add-on suite in each (the zip
# installed as an extension; `make test` runs the same through ctest labels blender45, blender50).
bpy-env: configure
	$(PY) scripts/bpy_env.py ensure 4.5 --build $(BUILD)
	$(PY) scripts/bpy_env.py ensure 5.0 --build $(BUILD)

test-bpy: addon bpy-env
	cd $(BUILD) && ctest --output-on-failure -L 'blender45|blender50' -j $(JOBS)
