#include "checkpoints/checkpointer.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <iostream>
#include <regex>
#include <stdexcept>

#include "checkpoints/checkpoint_store.h"
#include "checkpoints/durable_file.h"
#include "checkpoints/rng_state.h"
#include "checkpoints/tensor_archive.h"
#include "common/sha256.h"

#ifndef CHIMERA_VERSION
#define CHIMERA_VERSION "unknown"
#endif

namespace chimera::checkpoints {
namespace fs = std::filesystem;

// One save between save() and its publication.
struct Checkpointer::Pending {
  int64_t step = 0;
  fs::path staging;
  fs::path final_dir;
  Manifest manifest;  // rank 0: everything but ranks/files of the rank files
  std::vector<std::pair<std::string, std::string>> files;  // name -> serialized bytes (freed once written)
  std::vector<Manifest::File> written;                     // name, sha256, size of what this rank wrote
  std::string error;                                       // first local failure
  std::thread worker;
  std::atomic<bool> done{false};
};

namespace {

bool valid_file_token(const std::string& name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-';
  });
}

std::string utc_now() {
  std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char text[32];
  std::strftime(text, sizeof(text), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

// Writes every serialized file of `pending` into its staging folder (any thread).
void write_files(Checkpointer::Pending* pending);

}  // namespace

std::string Checkpointer::step_name(int64_t step) {
  char name[40];
  std::snprintf(name, sizeof(name), "step-%06lld", static_cast<long long>(step));
  return name;
}

Checkpointer::Checkpointer(CheckpointerOptions options, Collective collective)
    : options_(std::move(options)), collective_(std::move(collective)) {
  if (options_.run_dir.empty()) throw std::invalid_argument("checkpoint: run_dir is empty");
  if (options_.keep < 1) throw std::invalid_argument("checkpoint.keep: must be >= 1");
  if (collective_.world_size < 1 || collective_.rank < 0 || collective_.rank >= collective_.world_size) {
    throw std::invalid_argument("checkpoint: rank " + std::to_string(collective_.rank) + " is outside world size " +
                                std::to_string(collective_.world_size));
  }
  dir_ = CheckpointStore::checkpoints_dir(options_.run_dir);
}

Checkpointer::~Checkpointer() {
  if (!pending_) return;
  if (pending_->worker.joinable()) pending_->worker.join();
  std::cerr << "checkpoint: warning: rank " << collective_.rank << ": asynchronous checkpoint "
            << step_name(pending_->step) << " was written but never published (call Checkpointer::wait())\n";
}

void Checkpointer::stage(const std::string& name) const {
  if (options_.on_stage) options_.on_stage(name);
}

void Checkpointer::agree_or_throw(bool ok, const std::string& error, const std::string& phase, int64_t step) {
  const bool all = collective_.all(ok);
  const std::string prefix = "checkpoint " + step_name(step) + " in " + dir_.string() + ": ";
  if (!ok) throw std::runtime_error(prefix + "rank " + std::to_string(collective_.rank) + " failed " + phase + ": " + error);
  if (!all) throw std::runtime_error(prefix + "another rank failed " + phase + " (see its log)");
}

void Checkpointer::save(const SaveRequest& request) {
  finish_pending();
  auto pending = std::make_unique<Pending>();
  pending->step = request.step;
  pending->staging = dir_ / (".tmp-" + step_name(request.step));
  pending->final_dir = dir_ / step_name(request.step);

  // 1. Rank 0 prepares a clean temp folder.
  std::string error;
  if (collective_.is_root()) {
    try {
      fs::create_directories(dir_);
      for (const auto& entry : fs::directory_iterator(dir_)) {
        // No save is in flight here, so any temp folder is a leftover of a killed save.
        if (entry.path().filename().string().rfind(".tmp-", 0) == 0) durable::remove_tree(entry.path());
      }
      fs::create_directory(pending->staging);
      durable::sync_dir(dir_);
    } catch (const std::exception& e) {
      error = e.what();
    }
  }
  if (error.empty()) stage("staged");
  agree_or_throw(error.empty(), error, "preparing the temp folder", request.step);

  // 2a. Serialize this rank's share now: later in-place updates cannot leak in.
  try {
    torch::serialize::OutputArchive rank_archive;
    const RngState rng = RngState::capture();
    rank_archive.write("rng.cpu", rng.cpu);
    for (size_t i = 0; i < rng.cuda.size(); ++i) rank_archive.write("rng.cuda." + std::to_string(i), rng.cuda[i]);
    for (const auto& [name, t] : request.rank_tensors) rank_archive.write("tensor." + name, t.detach().to(torch::kCPU));
    for (const auto& [name, bytes] : request.rank_blobs) rank_archive.write("blob." + name, blob_to_tensor(bytes));
    pending->files.emplace_back(Manifest::rank_file(collective_.rank), archive_to_bytes(rank_archive));

    if (collective_.is_root()) {
      Manifest& m = pending->manifest;
      m.step = request.step;
      m.epoch = request.epoch;
      m.world_size = collective_.world_size;
      m.created = utc_now();
      m.chimera_version = CHIMERA_VERSION;
      m.config = request.config;
      m.config_sha256 = common::Sha256::of_string(request.config);
      for (const auto& [name, module] : request.modules) {
        if (!valid_file_token(name)) throw std::invalid_argument("module name '" + name + "' must match [A-Za-z0-9_-]+");
        if (!module) throw std::invalid_argument("module '" + name + "' is null");
        if (m.find_module(name)) throw std::invalid_argument("module '" + name + "' given twice");
        Manifest::Module entry;
        entry.name = name;
        torch::serialize::OutputArchive archive;
        for (const auto& item : module->named_parameters(true)) {
          archive.write(item.key(), item.value().detach().to(torch::kCPU));
          entry.parameters += item.value().numel();
          ++entry.tensors;
        }
        for (const auto& item : module->named_buffers(true)) {
          archive.write(item.key(), item.value().detach().to(torch::kCPU), /*is_buffer=*/true);
          entry.buffers.push_back(item.key());
          ++entry.tensors;
        }
        pending->files.emplace_back(Manifest::module_file(name), archive_to_bytes(archive));
        m.modules.push_back(std::move(entry));
      }
      for (const auto& [name, optimizer] : request.optimizers) {
        if (!valid_file_token(name)) throw std::invalid_argument("optimizer name '" + name + "' must match [A-Za-z0-9_-]+");
        if (!optimizer) throw std::invalid_argument("optimizer '" + name + "' is null");
        torch::serialize::OutputArchive archive;
        optimizer->save(archive);
        pending->files.emplace_back(Manifest::optimizer_file(name), archive_to_bytes(archive));
        m.optimizers.push_back(name);
      }
      if (!request.tensors.empty() || !request.blobs.empty()) {
        torch::serialize::OutputArchive archive;
        for (const auto& [name, t] : request.tensors) {
          archive.write("tensor." + name, t.detach().to(torch::kCPU));
          m.tensors.push_back(name);
        }
        for (const auto& [name, bytes] : request.blobs) {
          archive.write("blob." + name, blob_to_tensor(bytes));
          m.blobs.push_back(name);
        }
        pending->files.emplace_back(Manifest::kExtraFile, archive_to_bytes(archive));
      }
    }
  } catch (const c10::Error& e) {
    pending->error = std::string("serializing: ") + e.what_without_backtrace();
  } catch (const std::exception& e) {
    pending->error = std::string("serializing: ") + e.what();
  }

  // 2b. Write (here or in the background); the agreement happens in finish_pending.
  Pending* raw = pending.get();
  if (!pending->error.empty()) {
    pending->done = true;
  } else if (options_.async) {
    pending->worker = std::thread([raw] { write_files(raw); });
  } else {
    write_files(raw);
  }
  pending_ = std::move(pending);
  if (!options_.async) finish_pending();
}

namespace {

void write_files(Checkpointer::Pending* pending) {
  try {
    for (auto& [name, bytes] : pending->files) {
      durable::write_file(pending->staging / name, bytes);
      pending->written.push_back({name, common::Sha256::of_string(bytes), static_cast<int64_t>(bytes.size())});
      std::string().swap(bytes);  // free the copy as soon as it is on disk
    }
  } catch (const std::exception& e) {
    pending->error = std::string("writing: ") + e.what();
  }
  pending->done = true;
}

}  // namespace

bool Checkpointer::poll() {
  const bool mine = !pending_ || pending_->done.load();
  if (!collective_.all(mine)) return false;
  finish_pending();
  return true;
}

void Checkpointer::wait() { finish_pending(); }

void Checkpointer::finish_pending() {
  // Every rank has the same number of saves in flight (0 or 1), so all take the same branch.
  if (!pending_) return;
  std::unique_ptr<Pending> pending = std::move(pending_);
  if (pending->worker.joinable()) pending->worker.join();
  if (pending->error.empty()) stage("written");
  agree_or_throw(pending->error.empty(), pending->error, "writing its files", pending->step);

  std::string error;
  if (collective_.is_root()) {
    try {
      publish(*pending);
    } catch (const std::exception& e) {
      error = e.what();
    }
  }
  agree_or_throw(error.empty(), error, "publishing", pending->step);
  last_published_ = pending->final_dir;
}

void Checkpointer::publish(Pending& pending) {
  Manifest& m = pending.manifest;
  // Rank 0's own files (not its rank file) were hashed while written.
  for (const auto& f : pending.written) {
    if (f.name.rfind("rank-", 0) != 0) m.files.push_back(f);
  }
  // Every rank's file: present, hashed, RNG copied into the manifest for inspection.
  for (int r = 0; r < m.world_size; ++r) {
    const std::string name = Manifest::rank_file(r);
    const fs::path path = pending.staging / name;
    if (!fs::exists(path)) {
      throw std::runtime_error("rank " + std::to_string(r) + " did not write " + path.string());
    }
    const std::string bytes = durable::read_file(path);
    m.files.push_back({name, common::Sha256::of_string(bytes), static_cast<int64_t>(bytes.size())});
    torch::serialize::InputArchive archive;
    load_archive_bytes(bytes, path.string(), archive);
    Manifest::Rank rank;
    rank.rank = r;
    for (const auto& [key, t] : read_all(archive, path.string())) {
      if (key == "rng.cpu") rank.cpu_rng = base64_encode(tensor_to_blob(t));
      if (key.rfind("rng.cuda.", 0) == 0) rank.cuda_rng.push_back(base64_encode(tensor_to_blob(t)));
    }
    m.ranks.push_back(std::move(rank));
  }
  const std::string text = m.to_yaml();
  durable::write_file(pending.staging / Manifest::kFileName, text);
  // sha256sum format, so `sha256sum -c manifest.sha256` works by hand too.
  durable::write_file(pending.staging / Manifest::kHashFileName, common::Sha256::of_string(text) + "  " + Manifest::kFileName + "\n");
  durable::sync_dir(pending.staging);
  stage("manifest");

  durable::rename_dir(pending.staging, pending.final_dir);
  durable::sync_dir(dir_);
  stage("renamed");

  durable::replace_file(dir_ / CheckpointStore::kLatestFile, step_name(pending.step) + "\n");
  stage("published");
  apply_retention(pending.final_dir);
}

void Checkpointer::apply_retention(const fs::path& keep_dir) {
  // Only now is the new checkpoint complete and published, so older ones may go.
  auto complete = CheckpointStore::list(dir_);
  std::vector<fs::path> doomed;
  const auto keep = static_cast<size_t>(options_.keep);
  if (complete.size() <= keep) return;
  for (size_t i = 0; i + keep < complete.size(); ++i) {
    if (complete[i].dir != keep_dir) doomed.push_back(complete[i].dir);
  }
  for (const auto& dir : doomed) {
    // Remove the manifest first: a half-deleted folder is then plainly incomplete.
    std::error_code ec;
    fs::remove(dir / Manifest::kFileName, ec);
    durable::remove_tree(dir, ec);
    if (ec) std::cerr << "checkpoint: warning: cannot delete " << dir << ": " << ec.message() << "\n";
  }
  durable::sync_dir(dir_);
}

}  // namespace chimera::checkpoints
