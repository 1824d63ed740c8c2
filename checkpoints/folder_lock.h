#pragma once
// An exclusive lock on a run folder or a cache folder for the life of the process: flock(2) on
// FOLDER/.lock, which names the holder (PID and host). A second chimera process given the same
// folder is refused at once, naming the holder, instead of two runs interleaving their files
// (one's config.yaml, the other's `latest`). The kernel drops the lock when the holder exits,
// however it ends, so a stale .lock file never blocks. On file systems without flock (some NFS
// mounts) the process goes on unlocked, with a warning that says so.
#include <filesystem>
#include <string>

namespace chimera::checkpoints {

class FolderLock {
 public:
  static constexpr const char* kFileName = ".lock";  // inside the locked folder

  // Creates `folder` if needed and locks it; `what` names it in errors ("train.out").
  // Throws std::runtime_error when another process holds it.
  FolderLock(const std::filesystem::path& folder, const std::string& what);
  ~FolderLock();
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

 private:
  int fd_ = -1;
};

}  // namespace chimera::checkpoints
