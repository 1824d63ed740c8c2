#include "trainer/eval/eval_metrics.h"

#include "monitoring/training_metrics.h"
#include "trainer/eval/accuracy.h"

namespace chimera::trainer {

void report_eval_accuracy(const ModelResult& result, monitoring::TrainingMetrics& metrics) {
  for (const SeqLenAccuracy& entry : result.table) {
    if (entry.accuracy.total == 0) continue;
    for (size_t k = 0; k < kThresholds.size(); ++k) {
      metrics.set_eval_accuracy(result.name, kThresholds[k].name, entry.seq_len,
                                static_cast<double>(entry.accuracy.within[k]) /
                                    static_cast<double>(entry.accuracy.total));
    }
  }
}

}  // namespace chimera::trainer
