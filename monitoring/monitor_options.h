#pragma once
// Plain values that configure monitoring for one rank. monitoring/ depends on
// nothing else in Chimera, so the trainer copies `monitoring.*` and the rank
// info it discovered into these (see trainer/config/monitoring_config.h).
#include <cstdint>
#include <stdexcept>
#include <string>

#include <unistd.h>

namespace chimera::monitoring {

// The pipeline stage a process runs; the value of the `stage` label.
enum class Stage { kTeacher, kDistill, kPretrain, kCache, kEval };

inline const char *stage_name(Stage stage) {
  switch (stage) {
  case Stage::kTeacher:
    return "teacher";
  case Stage::kDistill:
    return "distill";
  case Stage::kPretrain:
    return "pretrain";
  case Stage::kCache:
    return "cache";
  case Stage::kEval:
    return "eval";
  }
  return "unknown";
}

inline Stage parse_stage(const std::string &name) {
  if (name == "teacher")
    return Stage::kTeacher;
  if (name == "distill")
    return Stage::kDistill;
  if (name == "pretrain")
    return Stage::kPretrain;
  if (name == "cache")
    return Stage::kCache;
  if (name == "eval")
    return Stage::kEval;
  throw std::invalid_argument("monitoring: unknown stage '" + name +
                              "' (must be one of teacher|distill|pretrain|cache|eval)");
}

// How a process that ended cleanly ended: its work done (exit 0), or stopped
// with a checkpoint to be requeued (exit 75). The value of the `outcome` label
// of chimera_run_finished_timestamp_seconds; a crash sets neither.
enum class RunEnd { kComplete, kRequeue };

inline const char *run_end_name(RunEnd end) {
  return end == RunEnd::kComplete ? "complete" : "requeue";
}

// This machine's host name (the default `host` label).
inline std::string local_host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof(buf) - 1) != 0 || buf[0] == '\0')
    return "localhost";
  return buf;
}

// Who this process is; the trainer fills it from its process group.
struct RankInfo {
  int rank = 0;
  int local_rank = 0; // picks the port: port + local_rank
  int world_size = 1;
  std::string host; // "" = this machine's host name
};

// Mirrors `monitoring.*` one to one.
struct MonitorOptions {
  bool enabled = true;            // serve /metrics
  std::string bind = "127.0.0.1"; // exporter bind address
  int port = 9400;                // base port; each rank adds its local rank
  bool next_free_port = false;    // take the next free port instead of failing
  std::string advertise_host =
      ""; // host written to the SD file ("" = bind, or host name for 0.0.0.0)
  std::string sd_file = "";     // file-SD JSON written by rank 0 ("" = none)
  std::string pushgateway = ""; // host:port ("" = no push)
  double push_every_s = 0;      // push period; 0 = only at the end
  double push_timeout_s = 10;   // how long finish() waits for the last push
  std::string job = "chimera";  // value of the `job` label
  int64_t checkpoint_every_steps =
      0; // for the expected checkpoint interval (0 = no checkpoints)
};

} // namespace chimera::monitoring
