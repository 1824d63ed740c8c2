// `chimera pretrain-encoder`: masked-image-modelling pre-training of the frame encoder's ViT.
#include "trainer/cli/command.h"
#include "trainer/pretrain_stage.h"

namespace chimera::cli {

void add_pretrain_encoder_command(CommandSet& commands) {
  static CommonArgs args;
  commands.add("pretrain-encoder",
               "Pre-train the frame encoder's ViT by masked-image modelling on training frames (writes "
               "<pretrain.out>/encoder.pt for model.encoder.weights)",
               args, [] { return trainer::run_encoder_pretraining(args.load()); });
}

}  // namespace chimera::cli
