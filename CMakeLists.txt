# Builds tracer/_core, the C++ core of the Whitted tracer, as a nanobind extension.
# scikit-build-core drives this file; `pip install .` (or the Makefile) is the way in.
cmake_minimum_required(VERSION 3.18...3.31)
project(tracer_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# -march=native is worth ~20 % here; turn it off when building a wheel for other machines.
option(TRACER_NATIVE "Tune the core for the building machine's CPU" ON)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# Only bindings.cpp sees Python; the renderer itself is plain C++.
nanobind_add_module(_core NB_STATIC
  tracer/src/bindings.cpp
  tracer/src/render.cpp
  tracer/src/explain.cpp
  tracer/src/bvh.cpp
  tracer/src/packet.cpp
  tracer/src/primary.cpp)
target_link_libraries(_core PRIVATE Threads::Threads)
# The ray-tree recorder behind tracer.ray_tree (explain) is a separate instantiation of the render's code,
# in explain.cpp alone: the render's own translation unit (render.cpp) is the same either way. OFF builds
# the core without it, for reports/bench.py to show that the render does not pay for it.
option(TRACER_RECORDER "Compile the ray-tree recorder (explain)" ON)
if(TRACER_RECORDER)
  set_source_files_properties(tracer/src/explain.cpp PROPERTIES COMPILE_DEFINITIONS WT_RECORDER=1)
else()
  set_source_files_properties(tracer/src/explain.cpp PROPERTIES COMPILE_DEFINITIONS WT_RECORDER=0)
endif()
# No -ffast-math: the core relies on IEEE NaN/Inf semantics to keep them out of the image.
# -fno-math-errno lets sqrt vectorise in the packet loops; IEEE semantics are otherwise kept.
target_compile_options(_core PRIVATE -O3 -fno-math-errno -Wall -Wextra)
# GCC 12 warns inside its own AVX-512 intrinsic headers (a false positive on _mm512 min/max).
set_source_files_properties(tracer/src/packet.cpp tracer/src/render.cpp tracer/src/explain.cpp PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized;-Wno-uninitialized")
if(TRACER_NATIVE)
  # Zen 4 and other AVX-512 chips: 512-bit vectors hold a whole packet of 8 doubles.
  target_compile_options(_core PRIVATE -march=native -mprefer-vector-width=512)
endif()

install(TARGETS _core LIBRARY DESTINATION tracer)

# Typed stubs (tracer/_core.pyi) for editors and type checkers, generated from the compiled module.
nanobind_add_stub(_core_stub
  MODULE _core
  OUTPUT _core.pyi
  PYTHON_PATH $<TARGET_FILE_DIR:_core>
  DEPENDS _core)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi DESTINATION tracer)
