#pragma once
// Prometheus file service discovery: rank 0 writes one target group per rank
// ({"targets": ["host:port"], "labels": {job, stage, rank}}), so a scrape
// config with `file_sd_configs` finds a multi-node job without hand edits.
#include <string>
#include <vector>

namespace chimera::monitoring {

// `endpoints[r]` is rank r's "host:port" (the caller gathers them from every
// rank); an empty entry (exporter disabled there) is left out. The file is
// replaced atomically (temp file + rename) because Prometheus watches it.
// Throws std::runtime_error naming the path when it cannot be written.
void write_file_sd(const std::string &path,
                   const std::vector<std::string> &endpoints,
                   const std::string &job, const std::string &stage);

// Removes the file at the clean end of a run, so Prometheus drops its targets
// instead of finding them down (ChimeraRankDown). A missing file is fine;
// other failures throw std::runtime_error naming the path.
void remove_file_sd(const std::string &path);

// The JSON text write_file_sd writes.
std::string file_sd_json(const std::vector<std::string> &endpoints,
                         const std::string &job, const std::string &stage);

} // namespace chimera::monitoring
