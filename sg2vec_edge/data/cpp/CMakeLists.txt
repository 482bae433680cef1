# The SingleStream harness (harness.hpp) behind ONNX Runtime's C++ API and LibTorch.
# `sg2vec-edge profile --runtime cpp-onnxruntime|cpp-libtorch` builds it on first use,
# here or on a board; by hand (docs/boards.md):
#   cmake -S export/cpp -B build/cpp -DCMAKE_BUILD_TYPE=Release -DHARNESS=libtorch \
#         -DLIBTORCH="$(python3 -c 'import torch.utils; print(torch.utils.cmake_prefix_path)')"
#   cmake -S export/cpp -B build/cpp -DCMAKE_BUILD_TYPE=Release -DHARNESS=onnxruntime \
#         -DONNXRUNTIME_ROOT=<an unpacked ONNX Runtime release: include/, lib/>
#   cmake --build build/cpp
# The libraries are found here. ONNX Runtime: under ONNXRUNTIME_ROOT (or the environment
# variable of that name) if given, else the system's folders and then
# ONNXRUNTIME_FALLBACK_INCLUDE; ONNXRUNTIME_INCLUDE_DIR and ONNXRUNTIME_LIBRARY, when
# given, are taken as they are. LibTorch: find_package(Torch) under LIBTORCH (an
# unpacked libtorch; or the environment variable) and CMAKE_PREFIX_PATH.
# What is not found is named in missing.txt in the build folder (a key: headers,
# library or libtorch; what; the variable that points at it; what it points at), for
# the program that builds it to phrase.
cmake_minimum_required(VERSION 3.18)
project(sg2vec_edge_harness CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(HARNESS "" CACHE STRING "onnxruntime or libtorch")

function(harness_missing key what variable points_at)
  file(WRITE "${CMAKE_BINARY_DIR}/missing.txt" "${key}\n${what}\n${variable}\n${points_at}\n")
  message(FATAL_ERROR "${what} not found: set ${variable} to ${points_at}")
endfunction()

if(HARNESS STREQUAL "libtorch")
  if(NOT LIBTORCH)
    set(LIBTORCH "$ENV{LIBTORCH}")
  endif()
  if(LIBTORCH)
    list(PREPEND CMAKE_PREFIX_PATH "${LIBTORCH}")
  endif()
  find_package(Torch QUIET)
  if(NOT Torch_FOUND)
    harness_missing(libtorch "LibTorch's CMake config (Torch/TorchConfig.cmake)" LIBTORCH
                    "an unpacked libtorch, or install torch for the Python that builds it")
  endif()
  add_executable(harness_libtorch harness_libtorch.cpp)
  target_link_libraries(harness_libtorch "${TORCH_LIBRARIES}")
elseif(HARNESS STREQUAL "onnxruntime")
  if(NOT ONNXRUNTIME_ROOT)
    set(ONNXRUNTIME_ROOT "$ENV{ONNXRUNTIME_ROOT}")
  endif()
  set(release "an unpacked ONNX Runtime release (include/, lib/: github.com/microsoft/onnxruntime/releases)")
  if(ONNXRUNTIME_ROOT)
    # A release given is the one linked: nothing of the system's beside it.
    set(where PATHS "${ONNXRUNTIME_ROOT}" NO_DEFAULT_PATH)
    set(under " under ONNXRUNTIME_ROOT=${ONNXRUNTIME_ROOT}")
  else()
    set(where PATHS ${ONNXRUNTIME_FALLBACK_INCLUDE})
    set(under "")
  endif()
  find_path(ONNXRUNTIME_INCLUDE_DIR onnxruntime_cxx_api.h ${where} PATH_SUFFIXES include include/onnxruntime onnxruntime)
  if(NOT ONNXRUNTIME_INCLUDE_DIR)
    harness_missing(headers "ONNX Runtime's C++ headers (onnxruntime_cxx_api.h)${under}" ONNXRUNTIME_ROOT "${release}")
  endif()
  find_library(ONNXRUNTIME_LIBRARY NAMES onnxruntime libonnxruntime.so.1 ${where} PATH_SUFFIXES lib lib64)
  if(NOT ONNXRUNTIME_LIBRARY)
    harness_missing(library "ONNX Runtime's library (libonnxruntime.so)${under}" ONNXRUNTIME_ROOT "${release}")
  endif()
  add_executable(harness_onnxruntime harness_onnxruntime.cpp)
  target_include_directories(harness_onnxruntime PRIVATE "${ONNXRUNTIME_INCLUDE_DIR}")
  target_link_libraries(harness_onnxruntime "${ONNXRUNTIME_LIBRARY}")
  # The pip wheel names its library libonnxruntime.so.<version>, but its SONAME is
  # libonnxruntime.so.1: give the loader that name beside the program ($ORIGIN, so that
  # the build folder can be moved into the cache whole).
  file(CREATE_LINK "${ONNXRUNTIME_LIBRARY}" "${CMAKE_BINARY_DIR}/libonnxruntime.so.1" SYMBOLIC)
  set_target_properties(harness_onnxruntime PROPERTIES BUILD_RPATH "\$ORIGIN")
else()
  message(FATAL_ERROR "set HARNESS to onnxruntime or libtorch")
endif()
