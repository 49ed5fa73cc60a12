// AgentSnapshot and BackgroundSaver: saving from another thread (see qmigrate/agent.h).
#include <cassert>
#include <utility>

#include "qmigrate/agent.h"

namespace qmigrate {

void AgentSnapshot::take(const Agent& agent) {
  if (agent_) {
    *agent_ = agent;  // copy-assignment reuses the vectors' storage: a memcpy, no page faults
  } else {
    agent_.emplace(agent);
  }
}

SaveReport AgentSnapshot::save(Store& store, std::string_view table, std::string_view record_key,
                               const WriteOptions& options) const {
  assert(agent_);
  return agent_->save(store, table, record_key, options);
}

BackgroundSaver::BackgroundSaver(std::filesystem::path store_path, StoreOptions options)
    : store_path_(std::move(store_path)), store_options_(options) {}

BackgroundSaver::~BackgroundSaver() {
  if (thread_.joinable()) thread_.join();
}

bool BackgroundSaver::busy() const { return done_ && !done_->load(std::memory_order_acquire); }

void BackgroundSaver::join_and_collect() {
  if (thread_.joinable()) thread_.join();
  done_.reset();
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
}

bool BackgroundSaver::start(const Agent& agent, std::string table, std::string record_key,
                            const WriteOptions& options) {
  if (busy()) return false;
  join_and_collect();  // the finished thread; rethrows its error
  snapshot_.take(agent);
  done_ = std::make_shared<std::atomic<bool>>(false);
  thread_ = std::thread(
      [this, done = done_, table = std::move(table), record_key = std::move(record_key), options] {
        try {
          if (!store_)
            store_.emplace(Store::open(store_path_, Store::Access::kReadWrite, store_options_));
          snapshot_.save(*store_, table, record_key, options);
        } catch (...) {
          error_ = std::current_exception();
        }
        done->store(true, std::memory_order_release);
      });
  return true;
}

void BackgroundSaver::wait() { join_and_collect(); }

}  // namespace qmigrate
