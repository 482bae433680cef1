// The SingleStream protocol of `sg2vec-edge profile`, in C++: warm-up queries, then
// queries until both --min-queries and --duration are reached, one at batch size 1
// at a time, each timed on its own with the steady clock. The idle window is the
// caller's. Writes one JSON object on stdout and nothing else; errors go to stderr
// as one line, exit 2 for bad input, 1 for anything else.
#pragma once
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "inputs.hpp"

constexpr const char* HARNESS_SCHEMA = "sg2vec-edge.harness/1";

struct Options {
  std::string model_path, inputs_path;
  int64_t warmup = 100, min_queries = 1024, threads = 1;
  double duration_s = 10.0;
};

inline Options parse_options(int argc, char** argv) {
  Options o;
  auto value = [&](int& i) -> std::string {
    if (i + 1 >= argc) throw InputError(std::string(argv[i]) + " needs a value");
    return argv[++i];
  };
  auto whole = [](const std::string& flag, const std::string& text, int64_t low) {
    long long v = -1;
    if (!parse_whole(text, v) || v < low)
      throw InputError(flag + " must be a whole number of at least " + std::to_string(low) + ", not '" + text + "'");
    return static_cast<int64_t>(v);
  };
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "--model") o.model_path = value(i);
    else if (flag == "--inputs") o.inputs_path = value(i);
    else if (flag == "--warmup") o.warmup = whole(flag, value(i), 0);
    else if (flag == "--min-queries") o.min_queries = whole(flag, value(i), 1);
    else if (flag == "--threads") o.threads = whole(flag, value(i), 1);
    else if (flag == "--duration") {
      const std::string text = value(i);
      if (!parse_finite(text, o.duration_s) || !(o.duration_s > 0.0 && o.duration_s <= 86400.0))
        throw InputError("--duration must be a number of seconds above 0 and at most 86400, not '" + text + "'");
    } else throw InputError("unknown option '" + flag + "'");
  }
  if (o.model_path.empty() || o.inputs_path.empty())
    throw InputError("usage: " + std::string(argv[0]) +
                     " --model FILE --inputs FILE [--warmup N] [--min-queries N] [--duration S] [--threads N]");
  return o;
}

// One query: run input ``index`` and return the model's first output (log_probs or probs).
using Query = std::function<std::vector<float>(size_t index)>;

struct Run {
  std::vector<int64_t> warmup_ns, latencies_ns;
  std::vector<std::vector<float>> outputs;  // the first pass over the inputs, in order
  int64_t start_steady_ns = 0, end_steady_ns = 0, start_system_ns = 0, end_system_ns = 0;
};

inline int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

inline int64_t system_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

inline Run single_stream(const Query& query, size_t inputs, const Options& o) {
  Run run;
  size_t i = 0;
  auto timed = [&]() {
    const auto begin = std::chrono::steady_clock::now();
    std::vector<float> out = query(i % inputs);
    const auto end = std::chrono::steady_clock::now();
    if (i < inputs) run.outputs.push_back(std::move(out));
    ++i;
    return std::chrono::duration_cast<std::chrono::nanoseconds>(end - begin).count();
  };
  for (int64_t w = 0; w < o.warmup; ++w) run.warmup_ns.push_back(timed());
  const int64_t min_ns = static_cast<int64_t>(o.duration_s * 1e9);
  run.start_system_ns = system_ns();
  run.start_steady_ns = steady_ns();
  do {
    run.latencies_ns.push_back(timed());
  } while (static_cast<int64_t>(run.latencies_ns.size()) < o.min_queries || steady_ns() - run.start_steady_ns < min_ns);
  run.end_steady_ns = steady_ns();
  run.end_system_ns = system_ns();
  while (i < inputs) timed();  // outputs for every input, even when the run was shorter than one pass
  return run;
}

inline std::string json_string(const std::string& text) {
  std::string out = "\"";
  for (char c : text) {
    if (c == '"' || c == '\\') out += '\\', out += c;
    else if (static_cast<unsigned char>(c) < 0x20) {
      char escaped[8];
      std::snprintf(escaped, sizeof escaped, "\\u%04x", c);
      out += escaped;
    } else out += c;
  }
  return out + "\"";
}

template <class T>
void json_list(std::ostream& out, const std::vector<T>& values) {
  out << "[";
  for (size_t i = 0; i < values.size(); ++i) out << (i ? "," : "") << values[i];
  out << "]";
}

inline void write_json(std::ostream& out, const std::map<std::string, std::string>& facts, const Options& o,
                       const Run& run, const std::string& model) {
  out.precision(9);
  out << "{\"schema\":" << json_string(HARNESS_SCHEMA) << ",\"model\":" << json_string(model);
  for (const auto& [key, text] : facts) out << "," << json_string(key) << ":" << json_string(text);
#if defined(__VERSION__)
  out << ",\"compiler\":" << json_string(__VERSION__);
#endif
  out << ",\"intra_op_threads\":" << o.threads << ",\"warmup\":" << o.warmup << ",\"min_queries\":" << o.min_queries
      << ",\"duration_s\":" << o.duration_s << ",\"window\":{\"start_steady_ns\":" << run.start_steady_ns
      << ",\"end_steady_ns\":" << run.end_steady_ns << ",\"start_system_ns\":" << run.start_system_ns
      << ",\"end_system_ns\":" << run.end_system_ns << "},\"warmup_ns\":";
  json_list(out, run.warmup_ns);
  out << ",\"latencies_ns\":";
  json_list(out, run.latencies_ns);
  out << ",\"outputs\":[";
  for (size_t i = 0; i < run.outputs.size(); ++i) {
    out << (i ? "," : "");
    json_list(out, run.outputs[i]);
  }
  out << "]}\n";
}

// main() of both harnesses: ``body`` loads the model and returns its facts.
inline int harness_main(int argc, char** argv, const char* name,
                        const std::function<void(const Options&, std::ostream&)>& body) {
  try {
    const Options options = parse_options(argc, argv);
    body(options, std::cout);
    std::cout.flush();
    return std::cout ? 0 : 1;
  } catch (const InputError& e) {
    std::cerr << name << ": " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << name << ": " << e.what() << "\n";
    return 1;
  }
}
