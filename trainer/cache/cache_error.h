#pragma once
// Refused teacher-target cache input (missing/corrupt shard, a cache of another
// teacher, data set or plan, a segment end that is not cached): the CLI prints
// the one-line message and exits with code 2. Messages name the file (and the
// key, rank, episode or end) that is wrong.
#include <stdexcept>
#include <string>

namespace chimera::trainer::cache {

class CacheError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

}  // namespace chimera::trainer::cache
