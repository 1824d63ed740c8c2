#pragma once
// A training run's held-out validation curve (RUN/validation.jsonl, one JSON object per line,
// trainer/eval/FORMAT.md) and the plateau rule that can end the run early:
//
//   improvement: metric better than the best so far by more than min_delta
//   plateau:     `patience` validations in a row without an improvement (patience 0: never)
//
// The file is the curve's only state: a resumed run keeps the points up to its checkpoint's step
// (a crash may have left later ones) and so takes the same decisions as an uninterrupted run.
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace chimera::trainer {

struct ValidationPoint {
  int64_t step = 0;                  // optimizer steps done when validated
  int64_t seq_len = 0;               // T validated at
  int64_t episodes = 0;              // episodes scored
  int64_t queries = 0;               // queries scored
  std::array<double, 3> accuracy{};  // % within each of kThresholds (trainer/eval/accuracy.h)
  double rpe_loss = 0;               // L_RPE: the L1 distance of the 12 pose outputs, mean over the queries

  double metric(const std::string& name) const;  // rpe_loss | accuracy (2m/90°)
};

class ValidationCurve {
 public:
  // Reads `path` (absent: an empty curve), drops the points after `resumed_step` and, when that
  // dropped any, rewrites the file. Throws std::runtime_error naming the file and line for a
  // line that is not a validation point.
  ValidationCurve(std::filesystem::path path, std::string metric, int64_t patience, double min_delta,
                  int64_t resumed_step);

  // Adds a point and rewrites the file atomically.
  void add(const ValidationPoint& point);

  bool plateaued() const { return patience_ > 0 && since_best_ >= patience_; }
  // The best point so far (the first of equals), or null on an empty curve.
  const ValidationPoint* best() const { return best_ < 0 ? nullptr : &points_[static_cast<size_t>(best_)]; }
  // Validations since the best one (0 right after an improvement).
  int64_t since_best() const { return since_best_; }
  const std::vector<ValidationPoint>& points() const { return points_; }
  const std::string& metric() const { return metric_; }

 private:
  void track(const ValidationPoint& point);  // updates best_ and since_best_
  void write() const;

  std::filesystem::path path_;
  std::string metric_;
  int64_t patience_;
  double min_delta_;
  std::vector<ValidationPoint> points_;
  int64_t best_ = -1;
  int64_t since_best_ = 0;
};

}  // namespace chimera::trainer
