#pragma once
// predictions.h5 (`eval.save_predictions=true`): one row per evaluated query, so
// users can analyse results in Python (h5py). Appendable: a runner streams
// batches as it evaluates; one process writes a file (gather to rank 0 first, or
// write one file per rank).
//
// Schema "chimera.predictions" version 1 (root attributes `schema`, `version`);
// every dataset is chunked along the first axis and has N rows (N = queries):
//   model_names        (M,)   string    index -> ModelResult::name
//   model              (N,)   int32     index into model_names
//   episode            (N,)   int64     episode index in the evaluated split
//   seq_len            (N,)   int64     evaluated sequence length T (eval.seq_lens) the
//                                       query belongs to: memory_step == seq_len are Table 1's
//   memory_step        (N,)   int64     t of the memory M_t that answered
//   query_step         (N,)   int64     step of the query view
//   pred_translation   (N,3)  float32   metres, frame of the query's reference
//   pred_rotation      (N,9)  float32   raw decoder rotation, row-major (not projected)
//   true_translation   (N,3)  float32
//   true_rotation      (N,9)  float32   row-major
//   translation_error_m (N,)  float32   ||t - t*||_2
//   rotation_error_deg (N,)   float32   geodesic angle after SVD projection onto SO(3)
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "trainer/eval/accuracy.h"

namespace chimera::trainer {

// One batch of N queries answered by one model. Tensors on any device; integer
// tensors any integer dtype, floating ones any floating dtype.
struct PredictionBatch {
  torch::Tensor episode;      // (N,)
  torch::Tensor seq_len;      // (N,)
  torch::Tensor memory_step;  // (N,)
  torch::Tensor query_step;   // (N,)
  torch::Tensor pred12;       // (N, 12): translation (3) then rotation row-major (9), as pose_errors takes
  torch::Tensor true_t;       // (N, 3)
  torch::Tensor true_R;       // (N, 3, 3) or (N, 9)
  PoseErrors errors;          // (N,) each, from pose_errors(pred12, true_t, true_R)
};

class PredictionsWriter {
 public:
  // Creates (truncates) `path`; model_names fixes the model indices.
  PredictionsWriter(const std::string& path, std::vector<std::string> model_names, int64_t chunk_rows = 4096);
  ~PredictionsWriter();
  PredictionsWriter(const PredictionsWriter&) = delete;
  PredictionsWriter& operator=(const PredictionsWriter&) = delete;

  // Provenance: root attribute `chimera_version` and dataset `model_checkpoint_sha256` (M,), the
  // sha256 of each model's checkpoint manifest.yaml in model_names' order (as results.json has them).
  void set_provenance(const std::string& chimera_version, const std::vector<std::string>& checkpoint_sha256);
  void append(int model_index, const PredictionBatch& batch);
  int64_t rows() const { return rows_; }
  // Flushes, closes and renames the file from PATH.tmp onto PATH. A writer destroyed unclosed
  // (an error unwound past it) removes PATH.tmp: a file at PATH is complete.
  void close();

 private:
  void abandon();  // after a failure: the temp file goes, its HDF5 objects are left to the process's end

  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  int64_t num_models_ = 0;
  int64_t rows_ = 0;
};

// The whole file in memory (for tests and small analyses in C++).
struct PredictionsTable {
  std::vector<std::string> model_names;
  std::vector<int32_t> model;
  std::vector<int64_t> episode, seq_len, memory_step, query_step;
  std::vector<float> pred_translation, pred_rotation;  // (N*3), (N*9) row-major
  std::vector<float> true_translation, true_rotation;  // (N*3), (N*9)
  std::vector<float> translation_error_m, rotation_error_deg;
  size_t rows() const { return model.size(); }
};
PredictionsTable read_predictions(const std::string& path);

}  // namespace chimera::trainer
