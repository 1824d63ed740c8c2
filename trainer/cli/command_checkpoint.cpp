// `chimera checkpoint info|diff|export`: inspect, compare and export checkpoints.
//   chimera checkpoint info PATH [--json]        PATH: a checkpoint, or a run / checkpoints folder (-> its latest valid)
//   chimera checkpoint diff A B [--per-tensor]   max |a - b| over the model tensors
//   chimera checkpoint export CKPT OUT.h5        one HDF5 dataset per tensor, named by module path
// Exit codes: 0 ok; 2 refused input (missing/corrupt checkpoint, mismatched
// architectures, invalid checkpoint for `info`); 1 runtime failure.
#include <cstdio>
#include <iostream>

#include "checkpoints/checkpoint.h"
#include "checkpoints/checkpoint_diff.h"
#include "checkpoints/checkpoint_info.h"
#include "checkpoints/checkpoint_store.h"
#include "checkpoints/hdf5_export.h"
#include "trainer/cli/command.h"

namespace chimera::cli {

namespace {

struct CheckpointArgs {
  CLI::App* info = nullptr;
  CLI::App* diff = nullptr;
  CLI::App* export_ = nullptr;
  std::string path, a, b, out;
  bool json = false;
  bool per_tensor = false;
};

int run_info(const CheckpointArgs& args) {
  namespace ck = chimera::checkpoints;
  const auto dir = ck::CheckpointStore::resolve(args.path);
  const auto info = ck::CheckpointInfo::inspect(dir);
  std::cout << (args.json ? info.to_json() : info.to_text());
  if (!info.valid) {
    std::cerr << "chimera: error: " << info.problem << "\n";
    return 2;
  }
  return 0;
}

int run_diff(const CheckpointArgs& args) {
  namespace ck = chimera::checkpoints;
  const auto a = ck::Checkpoint::open(ck::CheckpointStore::resolve(args.a));
  const auto b = ck::Checkpoint::open(ck::CheckpointStore::resolve(args.b));
  const auto diff = ck::CheckpointDiff::compute(a, b);
  if (args.per_tensor) {
    for (const auto& t : diff.tensors) std::printf("%s %s %.9g\n", t.name.c_str(), t.shape.c_str(), t.max_abs);
  }
  std::printf("max_abs_diff: %.9g\n", diff.max_abs);
  return 0;
}

int run_export(const CheckpointArgs& args) {
  namespace ck = chimera::checkpoints;
  const auto ckpt = ck::Checkpoint::open(ck::CheckpointStore::resolve(args.path));
  const int64_t count = ck::export_hdf5(ckpt, args.out);
  std::cout << "exported " << count << " tensors of " << ckpt.dir().string() << " (step " << ckpt.step() << ") to "
            << args.out << "\n";
  return 0;
}

}  // namespace

void add_checkpoint_command(CommandSet& commands) {
  static CommonArgs args;
  static CheckpointArgs ck;
  commands.add("checkpoint", "Inspect, compare and export checkpoints (info | diff | export)", args, [] {
    if (ck.info->parsed()) return run_info(ck);
    if (ck.diff->parsed()) return run_diff(ck);
    return run_export(ck);
  }, [](CLI::App* sub) {
    sub->require_subcommand(1);
    ck.info = sub->add_subcommand("info", "Step, epoch, config summary, parameter count and validity");
    ck.info->add_option("path", ck.path, "checkpoint folder, or a run / checkpoints folder (its latest valid)")
        ->required();
    ck.info->add_flag("--json", ck.json, "machine-readable output");
    ck.diff = sub->add_subcommand("diff", "Max absolute parameter difference between two checkpoints");
    ck.diff->add_option("a", ck.a, "first checkpoint")->required();
    ck.diff->add_option("b", ck.b, "second checkpoint")->required();
    ck.diff->add_flag("--per-tensor", ck.per_tensor, "one line per tensor: name shape max_abs");
    ck.export_ = sub->add_subcommand("export", "Model weights to HDF5, one dataset per parameter");
    ck.export_->add_option("checkpoint", ck.path, "checkpoint folder")->required();
    ck.export_->add_option("out", ck.out, "output .h5 file")->required();
  });
}

}  // namespace chimera::cli
