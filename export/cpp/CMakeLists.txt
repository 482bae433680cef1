# C++ consumers of the exported sg2vec: LibTorch (TorchScript) and ONNX Runtime.
#   cmake -S export/cpp -B build/cpp -DCMAKE_PREFIX_PATH="$(python3 -c 'import torch.utils; print(torch.utils.cmake_prefix_path)')"
#   cmake --build build/cpp
# ONNX Runtime: -DONNXRUNTIME_INCLUDE_DIR=<headers> -DONNXRUNTIME_LIBRARY=<libonnxruntime.so.N>
cmake_minimum_required(VERSION 3.18)
project(sg2vec_edge_consumers CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Torch QUIET)
if(Torch_FOUND)
  add_executable(sg2vec_torchscript sg2vec_torchscript.cpp)
  target_link_libraries(sg2vec_torchscript "${TORCH_LIBRARIES}")
endif()

if(ONNXRUNTIME_INCLUDE_DIR AND ONNXRUNTIME_LIBRARY)
  add_executable(sg2vec_onnxruntime sg2vec_onnxruntime.cpp)
  target_include_directories(sg2vec_onnxruntime PRIVATE "${ONNXRUNTIME_INCLUDE_DIR}")
  target_link_libraries(sg2vec_onnxruntime "${ONNXRUNTIME_LIBRARY}")
  # The pip wheel names its library libonnxruntime.so.<version>, but its SONAME is
  # libonnxruntime.so.1: give the loader that name beside the program.
  file(CREATE_LINK "${ONNXRUNTIME_LIBRARY}" "${CMAKE_BINARY_DIR}/libonnxruntime.so.1" SYMBOLIC)
  set_target_properties(sg2vec_onnxruntime PROPERTIES BUILD_RPATH "${CMAKE_BINARY_DIR}")
endif()
