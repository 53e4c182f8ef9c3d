// `--shard I/N` of the campaign tools (sta sim dataset, sta eval): the part of a campaign one
// machine (a Slurm array task) does. Item k of the campaign's fixed order belongs to shard
// k mod N, so the shards partition it and every shard gets an even share of each viewpoint
// and sun; the results of all N merge exactly (sta eval --merge, docs/evaluation-campaigns.md).
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>

namespace sta {

struct Shard {
  int index = 0, count = 1;
  [[nodiscard]] bool takes(size_t item) const { return static_cast<int>(item % static_cast<size_t>(count)) == index; }
  [[nodiscard]] bool whole() const { return count == 1; }
  [[nodiscard]] std::string text() const { return std::to_string(index) + "/" + std::to_string(count); }
};

// "I/N" with 0 <= I < N (decimal digits only); std::invalid_argument naming what is wrong.
inline Shard parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  auto number = [&](const std::string& s, const char* what) {
    if (s.empty() || s.size() > 6 || s.find_first_not_of("0123456789") != std::string::npos)
      throw std::invalid_argument("--shard '" + text + "': " + what + " must be a whole number (expected I/N, e.g. 3/16)");
    return std::stoi(s);
  };
  if (slash == std::string::npos) throw std::invalid_argument("--shard '" + text + "': expected I/N, e.g. 3/16");
  Shard s{number(text.substr(0, slash), "I"), number(text.substr(slash + 1), "N")};
  if (s.count < 1 || s.index >= s.count)
    throw std::invalid_argument("--shard '" + text + "': expected 0 <= I < N (I counts from 0, as SLURM_ARRAY_TASK_ID does)");
  return s;
}

}  // namespace sta
