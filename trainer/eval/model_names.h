#pragma once
// Display names that stay apart within one eval. Two checkpoints of the same kind (Chimera at
// two λ, say) would both read "Chimera (ours)" in the report, the figures and predictions.h5;
// each name shared by several models gets the folder it was given as:
//   "Chimera (ours) [chimera]", "Chimera (ours) [chimera-lambda-0.01]".
// Where those folder names collide too (runs/a/chimera, runs/b/chimera), the whole given path.
#include <string>
#include <vector>

namespace chimera::trainer {

// names[i] is model i's display name, given_paths[i] the checkpoint path as the user wrote it
// (eval.checkpoints). Returns one name per model, unique unless two given paths are equal.
std::vector<std::string> unique_display_names(const std::vector<std::string>& names,
                                              const std::vector<std::string>& given_paths);

}  // namespace chimera::trainer
