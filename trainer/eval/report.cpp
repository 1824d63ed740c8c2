#include "trainer/eval/report.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "common/resource_path.h"
#include "trainer/eval/report_markdown.h"
#include "trainer/eval/results_json.h"

extern char** environ;

namespace chimera::trainer {
namespace {

// POSIX file helpers instead of std::filesystem: the LibTorch wheel exports its own
// std::filesystem symbols (built against another libstdc++), which the dynamic
// linker may pick (see checkpoints/durable_file.h).
bool is_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

void make_dirs(const std::string& path) {
  std::string partial;
  std::stringstream ss(path);
  std::string part;
  if (!path.empty() && path[0] == '/') partial = "/";
  while (std::getline(ss, part, '/')) {
    if (part.empty()) continue;
    partial += part + "/";
    if (::mkdir(partial.c_str(), 0755) != 0 && errno != EEXIST)
      throw std::runtime_error(path + ": cannot create directory (" + std::strerror(errno) + ")");
  }
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) throw std::runtime_error(path + ": not a directory");
}

std::string join(const std::string& dir, const std::string& name) {
  return !dir.empty() && dir.back() == '/' ? dir + name : dir + "/" + name;
}

// Exit code plot_report.py uses when matplotlib cannot be imported.
constexpr int kMissingMatplotlib = 3;

std::string read_tail(const std::string& path, size_t max_chars = 4000) {
  std::ifstream in(path);
  std::ostringstream ss;
  ss << in.rdbuf();
  std::string s = ss.str();
  return s.size() > max_chars ? s.substr(s.size() - max_chars) : s;
}

std::string utc_now() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace

std::string plot_script_path() {
  const char* env = std::getenv("CHIMERA_PLOT_SCRIPT");
  const std::string path = env && *env ? env : common::resource_path("trainer/eval/plot_report.py").string();
  if (!is_file(path))
    throw std::runtime_error(path + ": plot script not found (set CHIMERA_PLOT_SCRIPT to trainer/eval/plot_report.py)");
  return path;
}

void render_figures(const std::string& results_json, const std::string& figures_dir) {
  const std::string script = plot_script_path();
  make_dirs(figures_dir);
  const std::string log = join(figures_dir, "plot_report.log");

  // posix_spawnp rather than system(): no shell, so paths need no quoting.
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  // The interpreter CMake found (it has matplotlib after scripts/setup.sh), not
  // whatever `python3` a launcher's PATH resolves to; CHIMERA_PYTHON overrides.
  const char* chosen = std::getenv("CHIMERA_PYTHON");
  std::string python = chosen && *chosen ? chosen : CHIMERA_PYTHON;
  std::vector<std::string> args = {python, script, results_json, figures_dir};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, python.c_str(), &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0)
    throw std::runtime_error("cannot run " + python + " for " + script + " (" + std::strerror(rc) +
                             "): install python3 with matplotlib (scripts/setup.sh)");
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw std::runtime_error(script + ": waitpid failed: " + std::strerror(errno));
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
    ::unlink(log.c_str());
    return;
  }
  const std::string output = read_tail(log);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 127)
    throw std::runtime_error(python + " not found (needed by " + script + "): install python3 with matplotlib");
  if (WIFEXITED(status) && WEXITSTATUS(status) == kMissingMatplotlib)
    throw std::runtime_error("matplotlib is missing for python3 (needed by " + script +
                             "): pip install matplotlib (scripts/setup.sh)\n" + output);
  throw std::runtime_error(script + " failed on " + results_json + " (status " + std::to_string(status) + "):\n" +
                           output);
}

std::string render_report(const EvalResults& results, const std::string& out_dir) {
  make_dirs(out_dir);
  EvalResults r = results;
  if (r.chimera_version.empty()) r.chimera_version = CHIMERA_VERSION;
  if (r.created_utc.empty()) r.created_utc = utc_now();
  const std::string json_path = join(out_dir, "results.json");
  write_results_json(r, json_path);
  render_figures(json_path, join(out_dir, "figures"));
  const std::string md_path = join(out_dir, "report.md");
  {
    std::ofstream out(md_path, std::ios::trunc);
    if (!out) throw std::runtime_error(md_path + ": cannot open for writing");
    out << report_markdown(r, "figures");
    if (!out) throw std::runtime_error(md_path + ": write failed");
  }
  return md_path;
}

}  // namespace chimera::trainer
