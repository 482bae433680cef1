// The harness's inputs: one text file, "sg2vec-edge inputs, version 1".
//
// sg2vec: scene graphs, padded here exactly as sg2vec_edge.scenegraph.padding does in Python:
//   sg2vec-edge-inputs 1 sg2vec
//   clip                    a clip starts: the LSTM state is reset to zeros
//   graph N E               a frame of N nodes and E edges, then:
//   x_1 ... x_F             N lines, node i's F features (row i, mask 1)
//   src dst relation        E lines, an edge src -> dst (adds 1 at adjacency[r][dst][src])
// dpm: five 8-bit grayscale PGM files (64x64, oldest first) per window, paths
// relative to the inputs file, so that frames from any tool (ffmpeg, OpenCV) serve:
//   sg2vec-edge-inputs 1 dpm
//   window f0.pgm f1.pgm f2.pgm f3.pgm f4.pgm
// Blank lines and lines starting with '#' are skipped. Any other deviation is an
// InputError naming the file and line.
#pragma once
#include <cmath>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// A number from the whole of ``text`` (no sign of anything else), or false.
inline bool parse_whole(const std::string& text, long long& value) {
  size_t used = 0;
  try {
    value = std::stoll(text, &used);
  } catch (const std::exception&) {
    return false;
  }
  return !text.empty() && used == text.size();
}

inline bool parse_finite(const std::string& text, double& value) {
  size_t used = 0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    return false;
  }
  return !text.empty() && used == text.size() && std::isfinite(value);
}

// A whole number from one of the model's flat metadata keys (n_max, num_features,
// num_relations, lstm_dim), which the exporter writes as text.
inline int64_t metadata_int(const std::string& text, const std::string& key) {
  long long value = 0;
  if (!parse_whole(text, value) || value <= 0)
    throw InputError("the model's metadata has no whole number under " + key + ": export it again");
  return value;
}

struct PaddedFrame {
  std::vector<float> node_features, node_mask, adjacency;
  bool clip_start;
};

struct Dims {
  int64_t n_max, f, r;
};

class LineReader {
 public:
  explicit LineReader(const std::string& path) : path_(path), in_(path) {
    if (!in_) throw InputError("cannot open inputs file " + path);
  }
  // The next meaningful line, split into words; false at the end of the file.
  bool next(std::vector<std::string>& words) {
    std::string line;
    while (std::getline(in_, line)) {
      ++number_;
      std::istringstream split(line);
      words.clear();
      for (std::string word; split >> word;) words.push_back(word);
      if (!words.empty() && words[0][0] != '#') return true;
    }
    return false;
  }
  [[noreturn]] void fail(const std::string& what) const {
    throw InputError(path_ + ":" + std::to_string(number_) + ": " + what);
  }
  // The header line: magic, version, and the model the inputs are for.
  void header(const std::string& model) {
    std::vector<std::string> words;
    if (!next(words) || words.size() != 3 || words[0] != "sg2vec-edge-inputs" || words[1] != "1")
      fail("expected the header 'sg2vec-edge-inputs 1 MODEL'");
    if (words[2] != model) fail("these inputs are for " + words[2] + ", but the model is " + model);
  }
  int64_t whole(const std::string& word, int64_t low, int64_t high, const char* what) const {
    long long value = -1;
    if (!parse_whole(word, value) || value < low || value > high)
      fail(std::string(what) + " must be a whole number from " + std::to_string(low) + " to " +
           std::to_string(high) + ", not '" + word + "'");
    return value;
  }
  float finite(const std::string& word) const {
    double value = NAN;
    if (!parse_finite(word, value) || !std::isfinite(static_cast<float>(value)))
      fail("'" + word + "' is not a finite number");
    return static_cast<float>(value);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::ifstream in_;
  int number_ = 0;
};

// One frame's node list and edge list, padded to the model's N_max (the header's
// job, as sg2vec_edge.scenegraph.padding.pad_graph is Python's); a graph that does not fit is refused.
inline PaddedFrame read_graph(LineReader& reader, const std::vector<std::string>& words, const Dims& d,
                              bool clip_start) {
  if (words.size() != 3) reader.fail("expected 'graph NODES EDGES'");
  const int64_t n = reader.whole(words[1], 1, INT32_MAX, "a graph's node count");
  const int64_t e = reader.whole(words[2], 0, INT32_MAX, "a graph's edge count");
  if (n > d.n_max)
    reader.fail("the scene graph has " + std::to_string(n) + " nodes but the model was exported for N_max=" +
                std::to_string(d.n_max) + ": re-export with --max-nodes " + std::to_string(n) + " or more");
  PaddedFrame frame{std::vector<float>(d.n_max * d.f, 0.0f), std::vector<float>(d.n_max, 0.0f),
                    std::vector<float>(d.r * d.n_max * d.n_max, 0.0f), clip_start};
  std::vector<std::string> row;
  for (int64_t i = 0; i < n; ++i) {
    if (!reader.next(row)) reader.fail("the file ends inside a graph's node list");
    if (static_cast<int64_t>(row.size()) != d.f)
      reader.fail("a node has " + std::to_string(row.size()) + " features but the model takes F=" +
                  std::to_string(d.f));
    for (int64_t j = 0; j < d.f; ++j) frame.node_features[i * d.f + j] = reader.finite(row[j]);
    frame.node_mask[i] = 1.0f;
  }
  for (int64_t k = 0; k < e; ++k) {
    if (!reader.next(row)) reader.fail("the file ends inside a graph's edge list");
    if (row.size() != 3) reader.fail("expected an edge 'SRC DST RELATION'");
    const int64_t src = reader.whole(row[0], 0, n - 1, "an edge's source node");
    const int64_t dst = reader.whole(row[1], 0, n - 1, "an edge's destination node");
    const int64_t rel = reader.whole(row[2], 0, d.r - 1, "an edge's relation id");
    frame.adjacency[(rel * d.n_max + dst) * d.n_max + src] += 1.0f;  // repeated edges count, as in PyG
  }
  return frame;
}

inline std::vector<PaddedFrame> read_sg2vec_inputs(const std::string& path, const Dims& d) {
  LineReader reader(path);
  reader.header("sg2vec");
  std::vector<PaddedFrame> frames;
  std::vector<std::string> words;
  bool clip_start = false;
  while (reader.next(words)) {
    if (words[0] == "clip" && words.size() == 1) {
      clip_start = true;
    } else if (words[0] == "graph") {
      if (frames.empty() && !clip_start) reader.fail("the first graph must follow a 'clip' line");
      frames.push_back(read_graph(reader, words, d, clip_start));
      clip_start = false;
    } else {
      reader.fail("expected 'clip' or 'graph NODES EDGES', not '" + words[0] + "'");
    }
  }
  if (frames.empty()) reader.fail("the file holds no graph");
  return frames;
}

// An 8-bit binary PGM (P5) of side x side pixels, as raw 0-255 floats.
inline void read_pgm(const std::string& path, int64_t side, float* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open frame " + path);
  std::string magic;
  int64_t header[3] = {0, 0, 0};  // width, height, maxval
  in >> magic;
  for (auto& value : header) {
    while (in >> std::ws && in.peek() == '#') in.ignore(1 << 20, '\n');
    in >> value;
  }
  if (!in || magic != "P5" || header[2] != 255)
    throw InputError(path + " is not an 8-bit binary PGM (P5, maxval 255)");
  if (header[0] != side || header[1] != side)
    throw InputError(path + " is " + std::to_string(header[0]) + "x" + std::to_string(header[1]) +
                     ", the model takes " + std::to_string(side) + "x" + std::to_string(side) + " frames");
  in.get();  // the one whitespace byte before the pixels
  std::vector<unsigned char> pixels(side * side);
  in.read(reinterpret_cast<char*>(pixels.data()), static_cast<std::streamsize>(pixels.size()));
  if (!in) throw InputError(path + " ends before its " + std::to_string(pixels.size()) + " pixels");
  for (size_t i = 0; i < pixels.size(); ++i) out[i] = pixels[i];
}

// DPM windows [5, 1, side, side] each, from the PGM files the inputs file lists.
inline std::vector<std::vector<float>> read_dpm_inputs(const std::string& path, int64_t frames, int64_t side) {
  LineReader reader(path);
  reader.header("dpm");
  const std::string folder = path.find('/') == std::string::npos ? "" : path.substr(0, path.rfind('/') + 1);
  std::vector<std::vector<float>> windows;
  std::vector<std::string> words;
  while (reader.next(words)) {
    if (words[0] != "window" || static_cast<int64_t>(words.size()) != frames + 1)
      reader.fail("expected 'window' and " + std::to_string(frames) + " PGM files, oldest first");
    std::vector<float> window(frames * side * side);
    for (int64_t t = 0; t < frames; ++t) {
      const std::string& name = words[t + 1];
      read_pgm(name[0] == '/' ? name : folder + name, side, window.data() + t * side * side);
    }
    windows.push_back(std::move(window));
  }
  if (windows.empty()) reader.fail("the file holds no window");
  return windows;
}
