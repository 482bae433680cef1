// The SingleStream harness behind ONNX Runtime's C++ API (CPU execution provider).
//   harness_onnxruntime --model sg2vec.onnx --inputs inputs.txt [--warmup N] [--min-queries N]
//                       [--duration S] [--threads N]
#include <onnxruntime_cxx_api.h>

#include <array>

#include "harness.hpp"

namespace {

constexpr int64_t DPM_FRAMES = 5, DPM_SIZE = 64;

std::vector<float> first_output(std::vector<Ort::Value>& out) {
  const auto& value = out[0];
  const float* data = value.GetTensorData<float>();
  return std::vector<float>(data, data + value.GetTensorTypeAndShapeInfo().GetElementCount());
}

void run(const Options& o, std::ostream& out) {
  Ort::Env env(ORT_LOGGING_LEVEL_WARNING, "sg2vec-edge");
  Ort::SessionOptions options;
  options.SetIntraOpNumThreads(static_cast<int>(o.threads));
  options.SetInterOpNumThreads(1);
  options.SetExecutionMode(ExecutionMode::ORT_SEQUENTIAL);
  options.SetGraphOptimizationLevel(GraphOptimizationLevel::ORT_ENABLE_ALL);  // as the Python runtime
  Ort::Session session(env, o.model_path.c_str(), options);
  Ort::AllocatorWithDefaultOptions allocator;
  auto metadata = session.GetModelMetadata();
  auto text = [&](const char* key) {
    auto value = metadata.LookupCustomMetadataMapAllocated(key, allocator);
    return std::string(value ? value.get() : "");
  };
  const std::string model = text("model");
  auto memory = Ort::MemoryInfo::CreateCpu(OrtArenaAllocator, OrtMemTypeDefault);
  Run result;
  if (model == "sg2vec") {
    const Dims d{metadata_int(text("n_max"), "n_max"), metadata_int(text("num_features"), "num_features"),
                 metadata_int(text("num_relations"), "num_relations")};
    const int64_t state = metadata_int(text("lstm_dim"), "lstm_dim");
    auto frames = read_sg2vec_inputs(o.inputs_path, d);
    const std::array<int64_t, 3> x_shape{1, d.n_max, d.f}, state_shape{1, 1, state};
    const std::array<int64_t, 2> mask_shape{1, d.n_max};
    const std::array<int64_t, 4> adjacency_shape{1, d.r, d.n_max, d.n_max};
    std::vector<float> h(state), c(state);
    const char* inputs[] = {"node_features", "node_mask", "adjacency", "h0", "c0"};
    const char* outputs[] = {"log_probs", "h1", "c1"};
    auto tensor = [&](std::vector<float>& v, const int64_t* shape, size_t rank) {
      return Ort::Value::CreateTensor<float>(memory, v.data(), v.size(), shape, rank);
    };
    std::vector<std::array<Ort::Value, 5>> feeds;  // built once: a query is the Run call only
    for (auto& f : frames)
      feeds.push_back({tensor(f.node_features, x_shape.data(), 3), tensor(f.node_mask, mask_shape.data(), 2),
                       tensor(f.adjacency, adjacency_shape.data(), 4), tensor(h, state_shape.data(), 3),
                       tensor(c, state_shape.data(), 3)});
    result = single_stream(
        [&](size_t i) {
          if (frames[i].clip_start) std::fill(h.begin(), h.end(), 0.0f), std::fill(c.begin(), c.end(), 0.0f);
          auto got = session.Run(Ort::RunOptions{nullptr}, inputs, feeds[i].data(), 5, outputs, 3);
          std::copy_n(got[1].GetTensorData<float>(), state, h.begin());
          std::copy_n(got[2].GetTensorData<float>(), state, c.begin());
          return first_output(got);
        },
        frames.size(), o);
  } else if (model == "dpm") {
    auto windows = read_dpm_inputs(o.inputs_path, DPM_FRAMES, DPM_SIZE);
    const std::array<int64_t, 5> shape{1, DPM_FRAMES, 1, DPM_SIZE, DPM_SIZE};
    const char* inputs[] = {"frames"};
    const char* outputs[] = {"probs"};
    std::vector<Ort::Value> feeds;
    for (auto& w : windows)
      feeds.push_back(Ort::Value::CreateTensor<float>(memory, w.data(), w.size(), shape.data(), shape.size()));
    result = single_stream(
        [&](size_t i) {
          auto got = session.Run(Ort::RunOptions{nullptr}, inputs, &feeds[i], 1, outputs, 1);
          return first_output(got);
        },
        windows.size(), o);
  } else {
    throw InputError(o.model_path + " is not an sg2vec-edge export (no model in its metadata): export it again");
  }
  write_json(out, {{"runtime", "cpp-onnxruntime"}, {"library", "onnxruntime"},
                   {"library_version", OrtGetApiBase()->GetVersionString()},
                   {"header_api_version", std::to_string(ORT_API_VERSION)}},
             o, result, model);
}

}  // namespace

int main(int argc, char** argv) {
  return harness_main(argc, argv, "harness_onnxruntime", [](const Options& o, std::ostream& out) {
    try {
      run(o, out);
    } catch (const Ort::Exception& e) {
      // A file ONNX Runtime cannot load is the user's to fix, not a harness bug.
      throw InputError(std::string("ONNX Runtime: ") + e.what());
    }
  });
}
