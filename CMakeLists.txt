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

# The optimisation level of every object. -O0 is a quick build for checking the bench's A/B itself: it fuses
# no products into FMAs, so its images can differ from -O3's in the last bits.
set(TRACER_OPT "-O3" CACHE STRING "The core's optimisation flag")
# No -ffast-math: the core relies on IEEE NaN/Inf semantics to keep them out of the image.
# -fno-math-errno lets sqrt vectorise in the packet loops; IEEE semantics are otherwise kept.
set(tracer_options ${TRACER_OPT} -fno-math-errno -Wall -Wextra)
if(TRACER_NATIVE)
  # The chip's own vectors (tracer/src/simd.h): AVX-512 (8 doubles a register) where it has them, else
  # AVX2 and FMA (4), else plain arrays.
  list(APPEND tracer_options -march=native -mprefer-vector-width=512)
endif()
# GCC 12 warns inside its own AVX-512 intrinsic headers (a false positive on _mm512 min/max).
set_source_files_properties(tracer/src/packet.cpp tracer/src/render.cpp tracer/src/explain.cpp PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized;-Wno-uninitialized")

# The renderer itself: plain C++, no Python, compiled once and linked into each module below. The flags
# beyond tracer_options are the ones nanobind gives a module's own files, so the code is the same either way.
add_library(tracer_render OBJECT
  tracer/src/render.cpp
  tracer/src/bvh.cpp
  tracer/src/packet.cpp
  tracer/src/primary.cpp)
set_target_properties(tracer_render PROPERTIES POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden)
target_compile_options(tracer_render PRIVATE ${tracer_options} -fno-stack-protector -ffunction-sections -fdata-sections)

# The ray-tree recorder behind tracer.ray_tree (explain) is a separate instantiation of the render's code,
# in explain.cpp alone; the render's objects are the same either way. OFF builds the core without it.
option(TRACER_RECORDER "Compile the ray-tree recorder (explain)" ON)
# The bench's A/B (reports/ab.py) links a second module from the same render objects, without the recorder:
# its only difference from _core is explain.cpp.
option(TRACER_AB_NORECORDER "Also build _core_norecorder, the core without the recorder" OFF)

# Only bindings.cpp sees Python.
function(tracer_module name recorder)
  nanobind_add_module(${name} NB_STATIC
    tracer/src/bindings.cpp
    tracer/src/explain.cpp
    $<TARGET_OBJECTS:tracer_render>)
  target_link_libraries(${name} PRIVATE Threads::Threads)
  target_compile_definitions(${name} PRIVATE WT_RECORDER=${recorder})
  target_compile_options(${name} PRIVATE ${tracer_options})
  if(TRACER_NATIVE)
    target_compile_definitions(${name} PRIVATE WT_NATIVE=1)
  endif()
endfunction()

if(TRACER_RECORDER)
  tracer_module(_core 1)
else()
  tracer_module(_core 0)
endif()
if(TRACER_AB_NORECORDER)
  tracer_module(_core_norecorder 0)
endif()

install(TARGETS _core LIBRARY DESTINATION tracer)

# Typed stubs (tracer/_core.pyi) for editors and type checkers, generated from the compiled module.
nanobind_add_stub(_core_stub
  MODULE _core
  OUTPUT _core.pyi
  PYTHON_PATH $<TARGET_FILE_DIR:_core>
  DEPENDS _core)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi DESTINATION tracer)
