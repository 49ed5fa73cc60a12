// KeepBest (qmigrate/keep_best.h).
//
// The counter record (kKeepBestRecordKind, version 1) is one line of ASCII text, every double
// as the hexadecimal IEEE-754 bit pattern, so that it does not depend on the locale:
//   block_episodes episodes in_block block_sum_bits best_mean_bits best_at
#include <bit>
#include <cmath>
#include <cstring>
#include <locale>
#include <sstream>
#include <string>

#include "qmigrate/error.h"
#include "qmigrate/keep_best.h"

namespace qmigrate {
namespace {

std::string counter_key(std::string_view record_key) {
  return std::string(record_key) + ".keep_best";
}

}  // namespace

KeepBest::KeepBest(KeepBestOptions options) : options_(options) {
  if (options_.block_episodes < 1) {
    throw Error(Error::Kind::kInvalid, "invalid keep-best option: block_episodes must be >= 1");
  }
}

void KeepBest::record(const Agent& agent, double episode_return) {
  if (!std::isfinite(episode_return)) {
    throw Error(Error::Kind::kInvalid, "keep-best: an episode return must be finite");
  }
  ++episodes_;
  ++in_block_;
  block_sum_ += episode_return;
  if (in_block_ < options_.block_episodes) return;
  const double mean = block_sum_ / static_cast<double>(in_block_);
  in_block_ = 0;
  block_sum_ = 0.0;
  if (mean > best_mean_) {
    best_mean_ = mean;
    best_at_ = episodes_;
    best_ = agent;
  }
}

bool KeepBest::roll_back(Agent& agent) const {
  if (!best_) return false;
  agent = *best_;
  return true;
}

void KeepBest::save(Store& store, std::string_view table, std::string_view record_key,
                    bool replace) const {
  if (!best_) {
    throw Error(Error::Kind::kInvalid, "keep-best: nothing to save before the first block of " +
                                           std::to_string(options_.block_episodes) +
                                           " episodes has ended");
  }
  std::ostringstream text;
  text.imbue(std::locale::classic());
  text << std::hex << options_.block_episodes << ' ' << episodes_ << ' ' << in_block_ << ' '
       << std::bit_cast<uint64_t>(block_sum_) << ' ' << std::bit_cast<uint64_t>(best_mean_) << ' '
       << best_at_ << '\n';
  const std::string line = std::move(text).str();
  StoredRecord record;
  record.kind = std::string(kKeepBestRecordKind);
  record.version = kKeepBestRecordVersion;
  record.bytes.resize(line.size());
  std::memcpy(record.bytes.data(), line.data(), line.size());
  const std::string key = counter_key(record_key);
  if (!replace && store.get_record(key)) {
    throw Error(Error::Kind::kExists, store.path().string() + ": a record '" + key +
                                          "' exists already (save with replace to overwrite it)");
  }
  // Two transactions (Agent::save has its own and the store does not nest them): the agent
  // first, so that an interrupted save leaves the old counters beside a complete agent.
  best_->save(store, table, record_key, {.replace = replace});
  store.put_record(key, record);
}

KeepBest KeepBest::restore(const Store& store, std::string_view table,
                           std::string_view record_key) {
  const std::string key = counter_key(record_key);
  const std::string origin = store.path().string() + ": record '" + key + "'";
  const std::optional<StoredRecord> record = store.get_record(key);
  if (!record) {
    throw Error(Error::Kind::kNotFound,
                store.path().string() + ": there is no record '" + key + "'");
  }
  if (record->kind != kKeepBestRecordKind) {
    throw Error(Error::Kind::kInvalid,
                origin + " is a '" + record->kind + "' record, not a keep-best monitor's");
  }
  if (record->version != kKeepBestRecordVersion) {
    throw Error(Error::Kind::kUnsupported, origin + " has version " +
                                               std::to_string(record->version) +
                                               "; this qmigrate reads version 1");
  }
  std::string line(record->bytes.size(), '\0');
  if (!line.empty()) std::memcpy(line.data(), record->bytes.data(), line.size());
  std::istringstream in(line);
  in.imbue(std::locale::classic());
  KeepBestOptions options;
  uint64_t episodes = 0, in_block = 0, sum_bits = 0, best_bits = 0, best_at = 0;
  in >> std::hex >> options.block_episodes >> episodes >> in_block >> sum_bits >> best_bits >>
      best_at;
  in >> std::ws;
  const double sum = std::bit_cast<double>(sum_bits), best = std::bit_cast<double>(best_bits);
  if (in.fail() || !in.eof() || options.block_episodes < 1 || in_block >= options.block_episodes ||
      best_at > episodes || !std::isfinite(sum) || !std::isfinite(best)) {
    throw Error(Error::Kind::kCorruption, origin + " is damaged (not six consistent counters)");
  }
  KeepBest k(options);
  k.episodes_ = episodes;
  k.in_block_ = in_block;
  k.block_sum_ = sum;
  k.best_mean_ = best;
  k.best_at_ = best_at;
  k.best_ = Agent::restore(store, table, record_key);
  return k;
}

}  // namespace qmigrate
