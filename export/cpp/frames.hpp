// Padded sg2vec frames as the exported models take them, read from a raw file:
// for each frame, node_features [N_max*F], node_mask [N_max], adjacency [R*N_max*N_max],
// float32, native byte order. Filling them from a scene graph (node i -> row i,
// mask 1; edge src -> dst of relation r adds 1 at [r][dst][src]) is the caller's job.
#pragma once
#include <cstdint>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

struct Frame {
  std::vector<float> node_features, node_mask, adjacency;
};

// A whole number from one of the model's flat metadata keys (n_max, num_features,
// num_relations, lstm_dim), which the exporter writes as text.
inline int64_t metadata_int(const std::string& text, const std::string& key) {
  size_t used = 0;
  const int64_t value = text.empty() ? 0 : std::stoll(text, &used);
  if (text.empty() || used != text.size() || value <= 0)
    throw std::runtime_error("the model's metadata has no whole number under " + key + ": export it again");
  return value;
}

inline std::vector<Frame> read_frames(const std::string& path, int64_t n_max, int64_t f, int64_t r) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  std::vector<Frame> frames;
  while (in.peek() != EOF) {
    Frame frame{std::vector<float>(n_max * f), std::vector<float>(n_max), std::vector<float>(r * n_max * n_max)};
    for (auto* v : {&frame.node_features, &frame.node_mask, &frame.adjacency})
      in.read(reinterpret_cast<char*>(v->data()), static_cast<std::streamsize>(v->size() * sizeof(float)));
    if (!in) throw std::runtime_error(path + " ends inside a frame");
    frames.push_back(std::move(frame));
  }
  return frames;
}
