// `chimera info`: parameter counts per module, memory size and FLOPs of the configured models.
//   chimera info --config configs/paper-student.yaml [--json] [--seq-len T]
// The models are really constructed (one at a time; ~2.3 GB and ~3.4 GB at paper size), so the
// counts are those of the modules training will use.
#include <nlohmann/json.hpp>

#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "models/memories/memory_factory.h"
#include "models/model_stats.h"
#include "trainer/cli/command.h"
#include "trainer/model_factory.h"

namespace chimera::cli {

namespace {

struct ModelInfo {
  std::string name;
  std::vector<models::ParameterCount> params;
  int64_t total = 0;
  std::vector<std::pair<std::string, double>> flops;
};

std::string human(double v) {
  const char* units[] = {"", "K", "M", "G", "T", "P"};
  int u = 0;
  while (v >= 1000.0 && u < 5) {
    v /= 1000.0;
    ++u;
  }
  std::ostringstream os;
  os << std::fixed << std::setprecision(u == 0 ? 0 : 2) << v << units[u];
  return os.str();
}

}  // namespace

void add_info_command(CommandSet& commands) {
  static CommonArgs args;
  static bool json = false;
  static int64_t seq_len = 0;
  commands.add("info", "Parameter counts, memory size and FLOPs of the configured models", args, [] {
    const config::Config cfg = args.load();
    const int64_t frames = seq_len > 0 ? seq_len : cfg.train.max_len;
    const auto so = student_options(cfg);
    const auto to = teacher_options(cfg);
    const auto memory_shape = models::student_memory_shape(so.memory);
    int64_t memory_values = memory_shape.values;

    std::vector<ModelInfo> infos;
    {
      ModelInfo s;
      s.name = "student";
      {
        auto m = make_student(cfg, /*load_weights=*/false);
        s.params = models::parameter_breakdown(*m);
        s.total = models::count_parameters(*m);
        memory_values = m->memory_values();  // the memory's own count (= memory_shape.values)
      }
      const double obs = models::observation_encoder_flops(so.obs);
      const double update = models::student_memory_update_flops(so.memory);
      s.flops = {{"observation_per_frame", obs},
                 {"memory_update", update},
                 {"update_step", obs + update},
                 {"decode_per_query", models::student_memory_readout_flops(so.memory) +
                                          models::pose_decoder_flops(so.decoder, memory_shape.tokens, 1)}};
      infos.push_back(std::move(s));

      ModelInfo t;
      t.name = to.transformer.bottleneck ? "teacher" : "teacher (history transformer)";
      {
        auto m = make_teacher(cfg, false);
        t.params = models::parameter_breakdown(*m);
        t.total = models::count_parameters(*m);
      }
      const double tr = models::history_transformer_flops(to.transformer, frames);
      const int64_t mem_tokens = to.transformer.bottleneck ? to.transformer.tokens : frames;
      t.flops = {{"observation_per_frame", obs},
                 {"transformer_forward", tr},
                 {"forward", tr + static_cast<double>(frames) * obs},
                 {"decode_per_query", models::pose_decoder_flops(to.decoder, mem_tokens, 1)},
                 {"mim_per_query", models::mim_head_flops(to.mim, to.decoder.goal_encoder.num_patches(), mem_tokens, 1)}};
      infos.push_back(std::move(t));
    }

    if (json) {
      // Top level: params_total = student + teacher; params = each model's total and its
      // submodules under dotted names ("student", "student.memory", ...).
      nlohmann::ordered_json out;
      out["params_total"] = infos[0].total + infos[1].total;
      auto& params = out["params"];
      for (size_t k = 0; k < infos.size(); ++k) {
        const std::string prefix = k == 0 ? "student" : "teacher";
        params[prefix] = infos[k].total;
        for (const auto& p : infos[k].params) params[prefix + "." + p.name] = p.params;
      }
      out["memory_kind"] = so.memory.kind;
      out["memory_values"] = memory_values;
      out["seq_len"] = frames;
      for (size_t k = 0; k < infos.size(); ++k) {
        auto& model = out["models"][k == 0 ? "student" : "teacher"];
        model["params_total"] = infos[k].total;
        model["params"] = nlohmann::ordered_json::object();
        for (const auto& p : infos[k].params) model["params"][p.name] = p.params;
        for (const auto& [name, flops] : infos[k].flops) model["flops"][name] = flops;
      }
      std::cout << out.dump(2) << "\n";
      return 0;
    }
    for (const auto& info : infos) {
      std::cout << info.name << "\n";
      for (const auto& p : info.params) {
        std::cout << "  " << std::left << std::setw(28) << p.name << std::right << std::setw(14) << p.params << "  ("
                  << human(static_cast<double>(p.params)) << ")\n";
      }
      std::cout << "  " << std::left << std::setw(28) << "total" << std::right << std::setw(14) << info.total << "  ("
                << human(static_cast<double>(info.total)) << ")\n";
      for (const auto& [name, value] : info.flops) {
        std::cout << "  flops " << std::left << std::setw(22) << name << std::right << std::setw(14) << human(value)
                  << (name == "forward" || name == "transformer_forward" ? "  (T = " + std::to_string(frames) + ")" : "")
                  << "\n";
      }
    }
    std::cout << "memory (" << so.memory.kind << "): ";
    if (memory_shape.state.size() > 1) {
      for (size_t i = 0; i < memory_shape.state.size(); ++i) std::cout << (i ? " x " : "") << memory_shape.state[i];
      std::cout << " = ";
    }
    std::cout << memory_values << " values\n";
    return 0;
  }, [](CLI::App* sub) {
    sub->add_flag("--json", json, "print a JSON object instead of a table");
    sub->add_option("--seq-len", seq_len, "sequence length T for the teacher FLOPs (default: train.max_len)");
  });
}

}  // namespace chimera::cli
