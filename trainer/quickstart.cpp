#include "trainer/quickstart.h"

#include <chrono>
#include <filesystem>
#include <iostream>

#include "launch/rank_zero.h"
#include "trainer/distill_stage.h"
#include "trainer/eval/eval_runner.h"
#include "trainer/eval/report.h"
#include "trainer/eval/report_markdown.h"
#include "trainer/simulate_stage.h"
#include "trainer/teacher_stage.h"
#include "trainer/runtime.h"

namespace chimera::trainer {
namespace {

void banner(const std::string& text) {
  launch::rank_zero_only([&] { std::cout << "\n=== quickstart: " << text << " ===" << std::endl; });
}

// A stage that stopped early (preemption) ends the quickstart with its code.
void require_finished(int code, const std::string& stage) {
  if (code == kRequeueExitCode) throw std::runtime_error("quickstart: " + stage + " stopped early; run again to resume");
}

}  // namespace

int run_quickstart(const config::Config& base, const std::string& out_dir) {
  const auto start = std::chrono::steady_clock::now();
  const std::filesystem::path out = out_dir;
  config::Config config = base;
  config.data.train = (out / "data" / "train.h5").string();
  config.data.test = (out / "data" / "test.h5").string();
  config.train.out = (out / "teacher").string();
  config.checkpoint.resume = "auto";
  const StageOptions quiet{/*print_config=*/false};

  const int64_t eval_length = *std::max_element(config.eval.seq_lens.begin(), config.eval.seq_lens.end());
  if (!std::filesystem::exists(config.data.train)) {
    banner("simulate the training split");
    config::Config sim = config;
    sim.data.split = "train";
    sim.data.out = "";
    run_simulation(sim);
  }
  if (!std::filesystem::exists(config.data.test)) {
    banner("simulate the test split (held-out scenes, test-shift motion 25 cm / 10 deg)");
    config::Config sim = config;
    sim.data.split = "test";
    sim.data.out = "";
    sim.data.episodes = std::max<int64_t>(4, config.data.episodes / 4);
    sim.data.episode_length = eval_length;
    sim.data.forward_m = 0.25;
    sim.data.turn_deg = 10.0;
    run_simulation(sim);
  }

  banner("train the LBHT teacher");
  require_finished(run_teacher_training(config, quiet), "train-teacher");

  banner("distill the Chimera student from the teacher");
  config::Config chimera = config;
  chimera.distill.out = (out / "chimera").string();
  chimera.distill.teacher = "live";
  chimera.distill.teacher_checkpoint = config.train.out;
  require_finished(run_distillation(chimera, quiet), "distill");

  banner("train the Kinaema baseline (no distillation)");
  config::Config kinaema = config;
  kinaema.distill.out = (out / "kinaema").string();
  kinaema.distill.weight = 0.0;
  require_finished(run_distillation(kinaema, quiet), "distill --baseline");

  banner("evaluate teacher, Chimera and Kinaema on the test split");
  config::Config eval = config;
  eval.eval.split = "test";
  eval.eval.out = (out / "eval").string();
  eval.eval.checkpoints = {config.train.out, chimera.distill.out, kinaema.distill.out};
  const EvalResults results = run_evaluation(eval);
  launch::rank_zero_only([&] {
    const std::string report = render_report(results, eval.eval.out);
    const double minutes =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() / 60.0;
    std::cout << "\nMem-RPE accuracy (%) on the test split (" << results.settings.episodes
              << " episodes; columns: sequence length: threshold)\n\n"
              << accuracy_table_markdown(results) << "\nreport: " << report << "\nquickstart took " << minutes
              << " min\n";
  });
  return 0;
}

}  // namespace chimera::trainer
