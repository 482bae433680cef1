// Streams padded frames through sg2vec.torchscript.pt with LibTorch, carrying the
// LSTM state, and prints log p(no collision), log p(collision) per frame.
//   sg2vec_torchscript export/sg2vec.torchscript.pt frames.bin
#include <torch/script.h>

#include <cstdio>
#include <iostream>

#include "frames.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: sg2vec_torchscript MODEL.torchscript.pt FRAMES.bin\n";
    return 2;
  }
  try {
    torch::jit::ExtraFilesMap extra{{"n_max", ""}, {"num_features", ""}, {"num_relations", ""}, {"lstm_dim", ""}};
    auto model = torch::jit::load(argv[1], torch::kCPU, extra);
    model.eval();
    auto lookup = [&](const char* key) { return metadata_int(extra[key], key); };
    const int64_t n_max = lookup("n_max"), f = lookup("num_features"), r = lookup("num_relations");
    const int64_t state = lookup("lstm_dim");
    auto h = torch::zeros({1, 1, state}), c = torch::zeros({1, 1, state});
    torch::NoGradGuard no_grad;
    for (auto& frame : read_frames(argv[2], n_max, f, r)) {
      auto x = torch::from_blob(frame.node_features.data(), {1, n_max, f});
      auto mask = torch::from_blob(frame.node_mask.data(), {1, n_max});
      auto adjacency = torch::from_blob(frame.adjacency.data(), {1, r, n_max, n_max});
      auto out = model.forward({x, mask, adjacency, h, c}).toTuple();
      auto log_probs = out->elements()[0].toTensor();
      h = out->elements()[1].toTensor();
      c = out->elements()[2].toTensor();
      std::printf("%.9g %.9g\n", log_probs[0][0].item<float>(), log_probs[0][1].item<float>());
    }
  } catch (const std::exception& e) {
    std::cerr << "sg2vec_torchscript: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
