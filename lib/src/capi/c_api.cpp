// The C interface (qmigrate/c_api.h): handles around Agent and Store, every exception turned
// into a status and a thread-local message.
#include "qmigrate/c_api.h"

#include <chrono>
#include <cstring>
#include <exception>
#include <new>
#include <optional>
#include <span>
#include <string>
#include <utility>

#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/version.h"

struct qmigrate_store {
  qmigrate::Store store;
};

struct qmigrate_agent {
  qmigrate::Agent agent;
};

namespace {

thread_local std::string g_last_error;

qmigrate_status status_of(qmigrate::Error::Kind kind) {
  using Kind = qmigrate::Error::Kind;
  switch (kind) {
    case Kind::kInvalid:
      return QMIGRATE_INVALID;
    case Kind::kNotFound:
      return QMIGRATE_NOT_FOUND;
    case Kind::kExists:
      return QMIGRATE_EXISTS;
    case Kind::kCorruption:
      return QMIGRATE_CORRUPTION;
    case Kind::kUnsupported:
      return QMIGRATE_UNSUPPORTED;
    case Kind::kIo:
      return QMIGRATE_IO;
    case Kind::kEvaluation:
      return QMIGRATE_EVALUATION;
    case Kind::kBusy:
      return QMIGRATE_BUSY;
  }
  return QMIGRATE_INTERNAL;
}

qmigrate_status failed(qmigrate_status status, const char* message) {
  try {
    g_last_error = message;
  } catch (...) {
    g_last_error.clear();  // no memory for the message: the status still says what happened
  }
  return status;
}

// Runs f, mapping every exception to a status; the single place exceptions stop.
template <class F>
qmigrate_status guarded(F&& f) noexcept {
  try {
    f();
    return QMIGRATE_OK;
  } catch (const qmigrate::Error& e) {
    return failed(status_of(e.kind()), e.what());
  } catch (const std::bad_alloc&) {
    return failed(QMIGRATE_OUT_OF_MEMORY, "out of memory");
  } catch (const std::exception& e) {
    return failed(QMIGRATE_INTERNAL, e.what());
  } catch (...) {
    return failed(QMIGRATE_INTERNAL, "an unknown exception");
  }
}

void require(const void* pointer, const char* what) {
  if (pointer == nullptr) {
    throw qmigrate::Error(qmigrate::Error::Kind::kInvalid, std::string(what) + " is NULL");
  }
}

qmigrate::AgentOptions options_of(const qmigrate_agent_options& c) {
  qmigrate::AgentOptions o;
  switch (c.policy) {
    case QMIGRATE_GREEDY:
      o.policy = qmigrate::Policy::kGreedy;
      break;
    case QMIGRATE_EPSILON_GREEDY:
      o.policy = qmigrate::Policy::kEpsilonGreedy;
      break;
    case QMIGRATE_SOFTMAX:
      o.policy = qmigrate::Policy::kSoftmax;
      break;
    default:
      throw qmigrate::Error(qmigrate::Error::Kind::kInvalid,
                            "invalid agent option: policy " + std::to_string(c.policy) +
                                " is not one of greedy (0), epsilon-greedy (1), softmax (2)");
  }
  o.epsilon = c.epsilon;
  o.temperature = {
      c.tau_scale, c.tau_decay, c.tau_floor,
      c.tau_by_steps ? qmigrate::TemperatureClock::kSteps : qmigrate::TemperatureClock::kEpisodes};
  o.alpha = c.alpha;
  o.gamma = c.gamma;
  o.seed = c.seed;
  o.uncertainty_step.enabled = c.uncertainty_step != 0;
  o.uncertainty_step.width_scale = c.uncertainty_width_scale;
  o.reward_check.on_bad =
      c.reward_clamp ? qmigrate::BadReward::kClamp : qmigrate::BadReward::kRefuse;
  o.reward_check.min = c.reward_min;
  o.reward_check.max = c.reward_max;
  o.keep_intervals = c.keep_intervals != 0;
  return o;
}

qmigrate::ActionMask mask_of(const qmigrate_agent* agent, const unsigned char* allowed) {
  if (allowed == nullptr) return {};
  return {allowed, agent->agent.action_count()};
}

qmigrate::Transition transition_of(qmigrate_transition t) {
  switch (t) {
    case QMIGRATE_CONTINUES:
      return qmigrate::Transition::kContinues;
    case QMIGRATE_TERMINAL:
      return qmigrate::Transition::kTerminal;
    case QMIGRATE_TRUNCATED:
      return qmigrate::Transition::kTruncated;
  }
  throw qmigrate::Error(qmigrate::Error::Kind::kInvalid,
                        "transition " + std::to_string(static_cast<int>(t)) +
                            " is not one of continues (0), terminal (1), truncated (2)");
}

}  // namespace

extern "C" {

const char* qmigrate_version(void) {
  static const std::string text(qmigrate::version());
  return text.c_str();
}

const char* qmigrate_last_error(void) { return g_last_error.c_str(); }

const char* qmigrate_status_name(qmigrate_status status) {
  switch (status) {
    case QMIGRATE_OK:
      return "ok";
    case QMIGRATE_INVALID:
      return "invalid";
    case QMIGRATE_NOT_FOUND:
      return "not found";
    case QMIGRATE_EXISTS:
      return "exists";
    case QMIGRATE_CORRUPTION:
      return "corruption";
    case QMIGRATE_UNSUPPORTED:
      return "unsupported";
    case QMIGRATE_IO:
      return "io";
    case QMIGRATE_EVALUATION:
      return "evaluation";
    case QMIGRATE_OUT_OF_MEMORY:
      return "out of memory";
    case QMIGRATE_INTERNAL:
      return "internal";
    case QMIGRATE_BUSY:
      return "busy";
  }
  return "unknown status";
}

qmigrate_status qmigrate_store_open(const char* path, int read_write, qmigrate_store** out) {
  return guarded([&] {
    require(path, "path");
    require(out, "out");
    auto access =
        read_write ? qmigrate::Store::Access::kReadWrite : qmigrate::Store::Access::kReadOnly;
    *out = new qmigrate_store{qmigrate::Store::open(path, access)};
  });
}

qmigrate_status qmigrate_store_open_with_timeout(const char* path, int read_write,
                                                 int64_t busy_timeout_ms, qmigrate_store** out) {
  return guarded([&] {
    require(path, "path");
    require(out, "out");
    auto access =
        read_write ? qmigrate::Store::Access::kReadWrite : qmigrate::Store::Access::kReadOnly;
    qmigrate::StoreOptions options;
    options.busy_timeout = std::chrono::milliseconds(busy_timeout_ms);  // < 0: Store::open refuses
    *out = new qmigrate_store{qmigrate::Store::open(path, access, options)};
  });
}

void qmigrate_store_close(qmigrate_store* store) { delete store; }

qmigrate_status qmigrate_store_create_table(qmigrate_store* store, const char* schema_json,
                                            const char* table, double fill, int replace) {
  return guarded([&] {
    require(store, "store");
    require(schema_json, "schema_json");
    require(table, "table");
    qmigrate::QTable t;
    t.schema =
        qmigrate::Schema::from_json(schema_json, "the schema of table " + std::string(table));
    t.q.assign(t.schema.pair_count(), fill);
    store->store.write(table, t, R"({"kind":"untrained"})",
                       qmigrate::WriteOptions{.replace = replace != 0});
  });
}

void qmigrate_agent_options_default(qmigrate_agent_options* options) {
  if (options == nullptr) return;
  const qmigrate::AgentOptions o;
  options->policy = QMIGRATE_SOFTMAX;
  options->epsilon = o.epsilon;
  options->tau_scale = o.temperature.scale;
  options->tau_decay = o.temperature.decay;
  options->tau_floor = o.temperature.floor;
  options->tau_by_steps = 0;
  options->alpha = o.alpha;
  options->gamma = o.gamma;
  options->seed = o.seed;
  options->uncertainty_step = 0;
  options->uncertainty_width_scale = o.uncertainty_step.width_scale;
  options->reward_clamp = 0;
  options->reward_min = o.reward_check.min;
  options->reward_max = o.reward_check.max;
  options->keep_intervals = 0;
}

qmigrate_status qmigrate_agent_load(const qmigrate_store* store, const char* table,
                                    const qmigrate_agent_options* options, qmigrate_agent** out) {
  return guarded([&] {
    require(store, "store");
    require(table, "table");
    require(options, "options");
    require(out, "out");
    *out = new qmigrate_agent{qmigrate::Agent::load(store->store, table, options_of(*options))};
  });
}

qmigrate_status qmigrate_agent_restore(const qmigrate_store* store, const char* table,
                                       const char* record, const qmigrate_agent_options* options,
                                       qmigrate_agent** out) {
  return guarded([&] {
    require(store, "store");
    require(table, "table");
    require(record, "record");
    require(out, "out");
    *out = new qmigrate_agent{
        options ? qmigrate::Agent::restore(store->store, table, record, options_of(*options))
                : qmigrate::Agent::restore(store->store, table, record)};
  });
}

qmigrate_status qmigrate_agent_save(const qmigrate_agent* agent, qmigrate_store* store,
                                    const char* table, const char* record, int replace) {
  return guarded([&] {
    require(agent, "agent");
    require(store, "store");
    require(table, "table");
    require(record, "record");
    agent->agent.save(store->store, table, record, {.replace = replace != 0});
  });
}

qmigrate_status qmigrate_agent_try_save(const qmigrate_agent* agent, qmigrate_store* store,
                                        const char* table, const char* record, int replace,
                                        int only_changed_chunks) {
  return guarded([&] {
    require(agent, "agent");
    require(store, "store");
    require(table, "table");
    require(record, "record");
    const qmigrate::WriteOptions options{.replace = replace != 0,
                                         .only_changed_chunks = only_changed_chunks != 0};
    if (!agent->agent.try_save(store->store, table, record, options)) {
      throw qmigrate::Error(qmigrate::Error::Kind::kBusy,
                            store->store.path().string() +
                                ": the store is busy (another connection holds its write lock); "
                                "nothing was written");
    }
  });
}

void qmigrate_agent_free(qmigrate_agent* agent) { delete agent; }

uint64_t qmigrate_agent_state_count(const qmigrate_agent* agent) {
  return agent ? agent->agent.state_count() : 0;
}
uint64_t qmigrate_agent_action_count(const qmigrate_agent* agent) {
  return agent ? agent->agent.action_count() : 0;
}
uint64_t qmigrate_agent_episodes(const qmigrate_agent* agent) {
  return agent ? agent->agent.episodes() : 0;
}
uint64_t qmigrate_agent_steps(const qmigrate_agent* agent) {
  return agent ? agent->agent.steps() : 0;
}
double qmigrate_agent_episode_reward(const qmigrate_agent* agent) {
  return agent ? agent->agent.episode_reward() : 0.0;
}
double qmigrate_agent_temperature(const qmigrate_agent* agent) {
  return agent ? agent->agent.temperature() : 0.0;
}

qmigrate_status qmigrate_agent_parse_state(const qmigrate_agent* agent, const char* assignment,
                                           uint64_t* state) {
  return guarded([&] {
    require(agent, "agent");
    require(assignment, "assignment");
    require(state, "state");
    *state = agent->agent.parse_state(assignment);
  });
}

qmigrate_status qmigrate_agent_encode_state(const qmigrate_agent* agent, const uint64_t* digits,
                                            size_t count, uint64_t* state) {
  return guarded([&] {
    require(agent, "agent");
    if (count > 0) require(digits, "digits");
    require(state, "state");
    *state = agent->agent.encode_state_digits({digits, count});
  });
}

qmigrate_status qmigrate_agent_format_action(const qmigrate_agent* agent, uint64_t action,
                                             char* buffer, size_t size, size_t* needed) {
  return guarded([&] {
    require(agent, "agent");
    const std::string text = agent->agent.format_action(action);
    if (needed) *needed = text.size() + 1;
    if (buffer == nullptr || size < text.size() + 1) {
      throw qmigrate::Error(qmigrate::Error::Kind::kInvalid,
                            "the buffer for action '" + text + "' needs " +
                                std::to_string(text.size() + 1) + " bytes, it has " +
                                std::to_string(buffer ? size : 0));
    }
    std::memcpy(buffer, text.c_str(), text.size() + 1);
  });
}

qmigrate_status qmigrate_agent_act(qmigrate_agent* agent, uint64_t state,
                                   const unsigned char* allowed, uint64_t* action) {
  return guarded([&] {
    require(agent, "agent");
    require(action, "action");
    *action = allowed ? agent->agent.act(state, mask_of(agent, allowed)) : agent->agent.act(state);
  });
}

qmigrate_status qmigrate_agent_greedy(qmigrate_agent* agent, uint64_t state,
                                      const unsigned char* allowed, uint64_t* action) {
  return guarded([&] {
    require(agent, "agent");
    require(action, "action");
    *action = allowed ? agent->agent.greedy_action(state, mask_of(agent, allowed))
                      : agent->agent.greedy_action(state);
  });
}

qmigrate_status qmigrate_agent_probabilities(const qmigrate_agent* agent, uint64_t state,
                                             double* out, size_t count) {
  return guarded([&] {
    require(agent, "agent");
    require(out, "out");
    agent->agent.action_probabilities(state, {out, count});
  });
}

qmigrate_status qmigrate_agent_q_row(const qmigrate_agent* agent, uint64_t state,
                                     const double** row) {
  return guarded([&] {
    require(agent, "agent");
    require(row, "row");
    *row = agent->agent.q_row(state).data();
  });
}

qmigrate_status qmigrate_agent_learn(qmigrate_agent* agent, uint64_t state, uint64_t action,
                                     double reward, uint64_t next_state,
                                     qmigrate_transition transition) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.learn(state, action, reward, next_state, transition_of(transition));
  });
}

qmigrate_status qmigrate_agent_begin_episode(qmigrate_agent* agent) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.begin_episode();
  });
}

qmigrate_status qmigrate_agent_end_episode(qmigrate_agent* agent) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.end_episode();
  });
}

qmigrate_status qmigrate_agent_set_policy(qmigrate_agent* agent, qmigrate_policy policy) {
  return guarded([&] {
    require(agent, "agent");
    qmigrate_agent_options c{};
    c.policy = policy;
    agent->agent.set_policy(options_of(c).policy);
  });
}

qmigrate_status qmigrate_agent_set_epsilon(qmigrate_agent* agent, double epsilon) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.set_epsilon(epsilon);
  });
}

qmigrate_status qmigrate_agent_set_alpha(qmigrate_agent* agent, double alpha) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.set_alpha(alpha);
  });
}

qmigrate_status qmigrate_agent_set_gamma(qmigrate_agent* agent, double gamma) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.set_gamma(gamma);
  });
}

qmigrate_status qmigrate_agent_set_temperature(qmigrate_agent* agent, double scale, double decay,
                                               double floor, int by_steps) {
  return guarded([&] {
    require(agent, "agent");
    agent->agent.set_temperature(
        {scale, decay, floor,
         by_steps ? qmigrate::TemperatureClock::kSteps : qmigrate::TemperatureClock::kEpisodes});
  });
}

}  // extern "C"
