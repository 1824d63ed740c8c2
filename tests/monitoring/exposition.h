#pragma once
// Test helper: parses Prometheus text exposition into (name, labels) -> value.
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace chimera::monitoring::testing {

struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0;
};

inline std::vector<Sample> parse_exposition(const std::string &text) {
  std::vector<Sample> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#')
      continue;
    Sample s;
    size_t i = line.find_first_of("{ ");
    s.name = line.substr(0, i);
    if (i != std::string::npos && line[i] == '{') {
      ++i;
      while (line[i] != '}') {
        const size_t eq = line.find('=', i);
        const std::string key = line.substr(i, eq - i);
        std::string val;
        size_t j = eq + 2; // after ="
        for (; line[j] != '"'; ++j) {
          if (line[j] == '\\')
            ++j;
          val += line[j];
        }
        s.labels[key] = val;
        i = j + 1;
        if (line[i] == ',')
          ++i;
      }
      ++i;
    }
    const std::string v = line.substr(line.find_first_not_of(' ', i));
    s.value = v.rfind("NaN", 0) == 0 ? std::nan("")
                                     : std::stod(v.substr(0, v.find(' ')));
    out.push_back(std::move(s));
  }
  return out;
}

// The value of the one sample named `name` whose labels include `labels`.
inline double
find_value(const std::string &text, const std::string &name,
           const std::map<std::string, std::string> &labels = {}) {
  const Sample *hit = nullptr;
  const auto samples = parse_exposition(text);
  for (const auto &s : samples) {
    if (s.name != name)
      continue;
    bool ok = true;
    for (const auto &[k, v] : labels)
      ok = ok && s.labels.count(k) && s.labels.at(k) == v;
    if (!ok)
      continue;
    if (hit)
      throw std::runtime_error("more than one series " + name + " matches");
    hit = &s;
  }
  if (!hit)
    throw std::runtime_error("no series " + name + " in\n" + text);
  return hit->value;
}

inline bool has_series(const std::string &text, const std::string &name,
                       const std::map<std::string, std::string> &labels = {}) {
  try {
    find_value(text, name, labels);
    return true;
  } catch (const std::runtime_error &) {
    return false;
  }
}

} // namespace chimera::monitoring::testing
