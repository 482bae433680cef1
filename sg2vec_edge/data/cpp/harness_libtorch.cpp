// The SingleStream harness behind LibTorch (the TorchScript file, CPU).
//   harness_libtorch --model sg2vec.torchscript.pt --inputs inputs.txt [--warmup N] [--min-queries N]
//                    [--duration S] [--threads N]
#include <ATen/Parallel.h>
#include <torch/script.h>
#include <torch/version.h>

#include "harness.hpp"

namespace {

constexpr int64_t DPM_FRAMES = 5, DPM_SIZE = 64;

std::vector<float> values(const at::Tensor& t) {
  auto flat = t.contiguous();
  return std::vector<float>(flat.data_ptr<float>(), flat.data_ptr<float>() + flat.numel());
}

void run(const Options& o, std::ostream& out) {
  at::set_num_interop_threads(1);  // one query at a time: as ONNX Runtime's sequential executor
  at::set_num_threads(static_cast<int>(o.threads));
  torch::jit::ExtraFilesMap extra{
      {"model", ""}, {"n_max", ""}, {"num_features", ""}, {"num_relations", ""}, {"lstm_dim", ""}};
  torch::jit::Module module;
  try {
    module = torch::jit::load(o.model_path, torch::kCPU, extra);
  } catch (const c10::Error& e) {
    throw InputError("LibTorch cannot load " + o.model_path + " as TorchScript: " +
                     e.what_without_backtrace());
  }
  module.eval();
  torch::InferenceMode inference;
  const std::string model = extra["model"];
  Run result;
  if (model == "sg2vec") {
    const Dims d{metadata_int(extra["n_max"], "n_max"), metadata_int(extra["num_features"], "num_features"),
                 metadata_int(extra["num_relations"], "num_relations")};
    const int64_t state = metadata_int(extra["lstm_dim"], "lstm_dim");
    auto frames = read_sg2vec_inputs(o.inputs_path, d);
    std::vector<std::array<at::Tensor, 3>> feeds;  // built once: a query is the forward call only
    for (auto& f : frames)
      feeds.push_back({torch::from_blob(f.node_features.data(), {1, d.n_max, d.f}),
                       torch::from_blob(f.node_mask.data(), {1, d.n_max}),
                       torch::from_blob(f.adjacency.data(), {1, d.r, d.n_max, d.n_max})});
    const auto zeros = torch::zeros({1, 1, state});
    at::Tensor h = zeros, c = zeros;
    result = single_stream(
        [&](size_t i) {
          if (frames[i].clip_start) h = zeros, c = zeros;
          auto got = module.forward({feeds[i][0], feeds[i][1], feeds[i][2], h, c}).toTuple();
          h = got->elements()[1].toTensor();
          c = got->elements()[2].toTensor();
          return values(got->elements()[0].toTensor());
        },
        frames.size(), o);
  } else if (model == "dpm") {
    auto windows = read_dpm_inputs(o.inputs_path, DPM_FRAMES, DPM_SIZE);
    std::vector<at::Tensor> feeds;
    for (auto& w : windows) feeds.push_back(torch::from_blob(w.data(), {1, DPM_FRAMES, 1, DPM_SIZE, DPM_SIZE}));
    result = single_stream([&](size_t i) { return values(module.forward({feeds[i]}).toTensor()); },
                           windows.size(), o);
  } else {
    throw InputError(o.model_path + " is not an sg2vec-edge export (no model among its extra files): export it again");
  }
  const std::string version = std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) +
                              "." + std::to_string(TORCH_VERSION_PATCH);
  write_json(out, {{"runtime", "cpp-libtorch"}, {"library", "libtorch"}, {"library_version", version},
                   {"interop_threads", std::to_string(at::get_num_interop_threads())}},
             o, result, model);
}

}  // namespace

int main(int argc, char** argv) { return harness_main(argc, argv, "harness_libtorch", run); }
