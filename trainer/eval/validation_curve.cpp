#include "trainer/eval/validation_curve.h"

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "checkpoints/durable_file.h"
#include "trainer/eval/accuracy.h"

namespace chimera::trainer {
namespace {

bool higher_is_better(const std::string& metric) { return metric == "accuracy"; }

nlohmann::json to_json(const ValidationPoint& p) {
  nlohmann::json accuracy;
  for (size_t k = 0; k < kThresholds.size(); ++k) accuracy[kThresholds[k].name] = p.accuracy[k];
  return {{"step", p.step},       {"seq_len", p.seq_len}, {"episodes", p.episodes},
          {"queries", p.queries}, {"accuracy", accuracy}, {"rpe_loss", p.rpe_loss}};
}

ValidationPoint from_json(const nlohmann::json& j) {
  ValidationPoint p;
  p.step = j.at("step").get<int64_t>();
  p.seq_len = j.at("seq_len").get<int64_t>();
  p.episodes = j.at("episodes").get<int64_t>();
  p.queries = j.at("queries").get<int64_t>();
  for (size_t k = 0; k < kThresholds.size(); ++k)
    p.accuracy[k] = j.at("accuracy").at(kThresholds[k].name).get<double>();
  p.rpe_loss = j.at("rpe_loss").get<double>();
  return p;
}

}  // namespace

double ValidationPoint::metric(const std::string& name) const {
  if (name == "rpe_loss") return rpe_loss;
  if (name == "accuracy") return accuracy[2];
  throw std::invalid_argument("validation metric '" + name + "' is not rpe_loss or accuracy");
}

ValidationCurve::ValidationCurve(std::filesystem::path path, std::string metric, int64_t patience, double min_delta,
                                 int64_t resumed_step)
    : path_(std::move(path)), metric_(std::move(metric)), patience_(patience), min_delta_(min_delta) {
  std::ifstream in(path_);
  if (!in) return;
  bool dropped = false;
  std::string line;
  for (int line_number = 1; std::getline(in, line); ++line_number) {
    if (line.empty()) continue;
    ValidationPoint point;
    try {
      point = from_json(nlohmann::json::parse(line));
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error(path_.string() + ":" + std::to_string(line_number) + ": not a validation point (" +
                               e.what() + ")");
    }
    if (point.step > resumed_step) {
      dropped = true;
      continue;
    }
    points_.push_back(point);
    track(point);
  }
  if (dropped) write();
}

void ValidationCurve::add(const ValidationPoint& point) {
  points_.push_back(point);
  track(point);
  write();
}

void ValidationCurve::track(const ValidationPoint& point) {
  const double value = point.metric(metric_);
  const bool improved = [&] {
    if (best_ < 0) return true;
    const double best = points_[static_cast<size_t>(best_)].metric(metric_);
    return higher_is_better(metric_) ? value > best + min_delta_ : value < best - min_delta_;
  }();
  if (improved) {
    best_ = static_cast<int64_t>(points_.size()) - 1;
    since_best_ = 0;
  } else {
    ++since_best_;
  }
}

void ValidationCurve::write() const {
  std::ostringstream lines;
  for (const auto& point : points_) lines << to_json(point).dump() << "\n";
  checkpoints::durable::replace_file(path_, lines.str());
}

}  // namespace chimera::trainer
