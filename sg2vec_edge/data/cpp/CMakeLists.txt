# The SingleStream harness (harness.hpp) behind ONNX Runtime's C++ API and LibTorch.
# `sg2vec-edge profile --runtime cpp-onnxruntime|cpp-libtorch` builds it on first use;
# by hand (docs/boards.md):
#   cmake -S export/cpp -B build/cpp -DCMAKE_BUILD_TYPE=Release -DHARNESS=libtorch \
#         -DCMAKE_PREFIX_PATH="$(python3 -c 'import torch.utils; print(torch.utils.cmake_prefix_path)')"
#   cmake -S export/cpp -B build/cpp -DCMAKE_BUILD_TYPE=Release -DHARNESS=onnxruntime \
#         -DONNXRUNTIME_INCLUDE_DIR=<headers> -DONNXRUNTIME_LIBRARY=<libonnxruntime.so.N>
#   cmake --build build/cpp
cmake_minimum_required(VERSION 3.18)
project(sg2vec_edge_harness CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(HARNESS "" CACHE STRING "onnxruntime or libtorch")

if(HARNESS STREQUAL "libtorch")
  find_package(Torch REQUIRED)
  add_executable(harness_libtorch harness_libtorch.cpp)
  target_link_libraries(harness_libtorch "${TORCH_LIBRARIES}")
elseif(HARNESS STREQUAL "onnxruntime")
  if(NOT EXISTS "${ONNXRUNTIME_INCLUDE_DIR}/onnxruntime_cxx_api.h" OR NOT EXISTS "${ONNXRUNTIME_LIBRARY}")
    message(FATAL_ERROR "set ONNXRUNTIME_INCLUDE_DIR (with onnxruntime_cxx_api.h) and ONNXRUNTIME_LIBRARY")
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
