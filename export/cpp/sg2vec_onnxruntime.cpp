// Streams padded frames through sg2vec.onnx with the ONNX Runtime C++ API, carrying
// the LSTM state, and prints log p(no collision), log p(collision) per frame.
//   sg2vec_onnxruntime export/sg2vec.onnx frames.bin
#include <onnxruntime_cxx_api.h>

#include <array>
#include <cstdio>
#include <iostream>

#include "frames.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: sg2vec_onnxruntime MODEL.onnx FRAMES.bin\n";
    return 2;
  }
  try {
    Ort::Env env(ORT_LOGGING_LEVEL_WARNING, "sg2vec");
    Ort::SessionOptions options;
    options.SetIntraOpNumThreads(1);
    Ort::Session session(env, argv[1], options);
    Ort::AllocatorWithDefaultOptions allocator;
    auto metadata = session.GetModelMetadata();
    auto lookup = [&](const char* key) {
      auto value = metadata.LookupCustomMetadataMapAllocated(key, allocator);
      return metadata_int(value ? value.get() : "", key);
    };
    const int64_t n_max = lookup("n_max"), f = lookup("num_features"), r = lookup("num_relations");
    const int64_t state = lookup("lstm_dim");
    std::vector<float> h(state, 0.0f), c(state, 0.0f);
    auto memory = Ort::MemoryInfo::CreateCpu(OrtArenaAllocator, OrtMemTypeDefault);
    const char* inputs[] = {"node_features", "node_mask", "adjacency", "h0", "c0"};
    const char* outputs[] = {"log_probs", "h1", "c1"};
    const std::array<int64_t, 3> x_shape{1, n_max, f}, state_shape{1, 1, state};
    const std::array<int64_t, 2> mask_shape{1, n_max};
    const std::array<int64_t, 4> adjacency_shape{1, r, n_max, n_max};
    for (auto& frame : read_frames(argv[2], n_max, f, r)) {
      std::array<Ort::Value, 5> feed{
          Ort::Value::CreateTensor<float>(memory, frame.node_features.data(), frame.node_features.size(),
                                          x_shape.data(), x_shape.size()),
          Ort::Value::CreateTensor<float>(memory, frame.node_mask.data(), frame.node_mask.size(),
                                          mask_shape.data(), mask_shape.size()),
          Ort::Value::CreateTensor<float>(memory, frame.adjacency.data(), frame.adjacency.size(),
                                          adjacency_shape.data(), adjacency_shape.size()),
          Ort::Value::CreateTensor<float>(memory, h.data(), h.size(), state_shape.data(), state_shape.size()),
          Ort::Value::CreateTensor<float>(memory, c.data(), c.size(), state_shape.data(), state_shape.size())};
      auto out = session.Run(Ort::RunOptions{nullptr}, inputs, feed.data(), feed.size(), outputs, 3);
      const float* log_probs = out[0].GetTensorData<float>();
      std::copy_n(out[1].GetTensorData<float>(), state, h.begin());
      std::copy_n(out[2].GetTensorData<float>(), state, c.begin());
      std::printf("%.9g %.9g\n", log_probs[0], log_probs[1]);
    }
  } catch (const std::exception& e) {
    std::cerr << "sg2vec_onnxruntime: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
