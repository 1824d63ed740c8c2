#include "trainer/bench/bench_report.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <iomanip>
#include <sstream>

namespace chimera::bench {
namespace {

// A JSON string literal (quotes and every control character escaped; invalid UTF-8 replaced).
std::string json_string(const std::string& text) {
  return nlohmann::json(text).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string to_text(const Value& value, bool json) {
  if (const auto* d = std::get_if<double>(&value)) {
    std::ostringstream os;
    os << std::setprecision(6) << *d;
    return os.str();
  }
  if (const auto* i = std::get_if<int64_t>(&value)) return std::to_string(*i);
  const auto& s = std::get<std::string>(value);
  return json ? json_string(s) : s;
}

}  // namespace

double median(std::vector<double> samples) {
  if (samples.empty()) return 0.0;
  std::sort(samples.begin(), samples.end());
  const size_t n = samples.size();
  return n % 2 ? samples[n / 2] : 0.5 * (samples[n / 2 - 1] + samples[n / 2]);
}

void Report::print_table(std::ostream& os) const {
  for (const Record& record : records_) {
    for (size_t i = 0; i < record.fields.size(); ++i) {
      os << (i ? "  " : "") << record.fields[i].first << "=" << to_text(record.fields[i].second, false);
    }
    os << "\n";
  }
}

void Report::print_json(std::ostream& os) const {
  os << "[\n";
  for (size_t r = 0; r < records_.size(); ++r) {
    os << "  {";
    const auto& fields = records_[r].fields;
    for (size_t i = 0; i < fields.size(); ++i) {
      os << (i ? ", " : "") << json_string(fields[i].first) << ": " << to_text(fields[i].second, true);
    }
    os << "}" << (r + 1 < records_.size() ? "," : "") << "\n";
  }
  os << "]\n";
}

}  // namespace chimera::bench
