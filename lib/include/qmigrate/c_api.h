/* The C interface of the agent runtime, for controllers not written in C++ (C, and anything
 * with a C FFI: Python ctypes, Rust, Go). It wraps qmigrate/agent.h and qmigrate/store.h.
 *
 * Conventions:
 * - Handles are opaque; each *_open / *_load / *_restore has its *_close / *_free, which accept
 *   NULL. A store must outlive nothing: agents copy what they need from it.
 * - Every call that can fail returns a qmigrate_status; QMIGRATE_OK is 0. Results come back
 *   through out-parameters, written only on success. No C++ exception crosses this boundary.
 * - qmigrate_last_error() is the message of the last failing call of the calling thread (one
 *   sentence naming the file, table or item), valid until that thread's next failing call.
 * - A handle is used by one thread at a time; different handles are independent.
 *
 * Example:
 *   qmigrate_store* store = NULL;
 *   qmigrate_agent* agent = NULL;
 *   qmigrate_agent_options options;
 *   qmigrate_agent_options_default(&options);
 *   if (qmigrate_store_open("plant.db", 1, &store) != QMIGRATE_OK ||
 *       qmigrate_agent_load(store, "crossroad@2", &options, &agent) != QMIGRATE_OK) {
 *     fprintf(stderr, "%s\n", qmigrate_last_error());
 *   }
 *   uint64_t s, a;
 *   qmigrate_agent_parse_state(agent, "occ_v=3,occ_h=0,green=V", &s);
 *   qmigrate_agent_act(agent, s, NULL, &a);
 *   qmigrate_agent_learn(agent, s, a, -1.0, s2, QMIGRATE_CONTINUES);
 *   qmigrate_agent_save(agent, store, "crossroad@2-trained", "agent/crossroad", 1);
 *   qmigrate_agent_free(agent);
 *   qmigrate_store_close(store);
 */
#ifndef QMIGRATE_C_API_H
#define QMIGRATE_C_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef enum qmigrate_status {
  QMIGRATE_OK = 0,
  QMIGRATE_INVALID = 1,       /* bad input: an index out of range, a refused reward, an option */
  QMIGRATE_NOT_FOUND = 2,     /* no such file, table or record */
  QMIGRATE_EXISTS = 3,        /* a table or record exists already (save without replace) */
  QMIGRATE_CORRUPTION = 4,    /* stored bytes fail a checksum or a structural check */
  QMIGRATE_UNSUPPORTED = 5,   /* a newer format, a foreign database */
  QMIGRATE_IO = 6,            /* the operating system or SQLite refused (e.g. database locked) */
  QMIGRATE_EVALUATION = 7,    /* not returned by the agent calls */
  QMIGRATE_OUT_OF_MEMORY = 8, /* an allocation failed */
  QMIGRATE_INTERNAL = 9,      /* a bug: please report the message */
  QMIGRATE_BUSY = 10          /* another connection holds the store's lock: retry later */
} qmigrate_status;

typedef enum qmigrate_policy {
  QMIGRATE_GREEDY = 0,
  QMIGRATE_EPSILON_GREEDY = 1,
  QMIGRATE_SOFTMAX = 2
} qmigrate_policy;

/* How a learning step ended; QMIGRATE_TRUNCATED (a time limit) bootstraps like CONTINUES. */
typedef enum qmigrate_transition {
  QMIGRATE_CONTINUES = 0,
  QMIGRATE_TERMINAL = 1,
  QMIGRATE_TRUNCATED = 2
} qmigrate_transition;

typedef struct qmigrate_store qmigrate_store;
typedef struct qmigrate_agent qmigrate_agent;

/* The options of qmigrate::AgentOptions, flat; qmigrate_agent_options_default() fills in the
 * documented defaults (softmax, tau = e^(-0.1 n) + 0.5 by episode, alpha 0.1, gamma 0.9,
 * seed 1, non-finite rewards refused). */
typedef struct qmigrate_agent_options {
  qmigrate_policy policy;
  double epsilon;
  double tau_scale, tau_decay, tau_floor;
  int tau_by_steps; /* 0: tau follows the episode count, 1: the step count */
  double alpha;
  double gamma;
  uint64_t seed;
  int uncertainty_step;
  double uncertainty_width_scale;
  int reward_clamp; /* 0: refuse rewards outside [reward_min, reward_max], 1: clamp them */
  double reward_min, reward_max;
  int keep_intervals;
} qmigrate_agent_options;

/* The library's version, e.g. "0.1.0". */
const char* qmigrate_version(void);
const char* qmigrate_last_error(void);
/* "ok", "invalid", "not found", ... */
const char* qmigrate_status_name(qmigrate_status status);

/* read_write 0 opens an existing store read-only; 1 creates the file when needed. */
qmigrate_status qmigrate_store_open(const char* path, int read_write, qmigrate_store** out);
/* qmigrate_store_open with how long a call waits for another connection's lock before it
 * fails with QMIGRATE_BUSY (qmigrate_store_open: 10000 ms). */
qmigrate_status qmigrate_store_open_with_timeout(const char* path, int read_write,
                                                 int64_t busy_timeout_ms, qmigrate_store** out);
void qmigrate_store_close(qmigrate_store* store);
/* Stores an untrained table of a schema (JSON text, as in schemas/): every q is `fill`.
 * An existing table is QMIGRATE_EXISTS unless replace. */
qmigrate_status qmigrate_store_create_table(qmigrate_store* store, const char* schema_json,
                                            const char* table, double fill, int replace);

void qmigrate_agent_options_default(qmigrate_agent_options* options);
qmigrate_status qmigrate_agent_load(const qmigrate_store* store, const char* table,
                                    const qmigrate_agent_options* options, qmigrate_agent** out);
/* options NULL: the saved options; otherwise they replace them (the seed excepted). */
qmigrate_status qmigrate_agent_restore(const qmigrate_store* store, const char* table,
                                       const char* record, const qmigrate_agent_options* options,
                                       qmigrate_agent** out);
qmigrate_status qmigrate_agent_save(const qmigrate_agent* agent, qmigrate_store* store,
                                    const char* table, const char* record, int replace);
/* qmigrate_agent_save that never waits: QMIGRATE_BUSY at once, nothing written, when another
 * connection holds the store's write lock. only_changed_chunks 1 rewrites only the chunks
 * that changed since the last save (with replace). */
qmigrate_status qmigrate_agent_try_save(const qmigrate_agent* agent, qmigrate_store* store,
                                        const char* table, const char* record, int replace,
                                        int only_changed_chunks);
void qmigrate_agent_free(qmigrate_agent* agent);

uint64_t qmigrate_agent_state_count(const qmigrate_agent* agent);
uint64_t qmigrate_agent_action_count(const qmigrate_agent* agent);
uint64_t qmigrate_agent_episodes(const qmigrate_agent* agent);
uint64_t qmigrate_agent_steps(const qmigrate_agent* agent);
double qmigrate_agent_episode_reward(const qmigrate_agent* agent);
double qmigrate_agent_temperature(const qmigrate_agent* agent);

/* Observations: "occ_v=3,occ_h=0,green=V", or one digit per state feature in schema order. */
qmigrate_status qmigrate_agent_parse_state(const qmigrate_agent* agent, const char* assignment,
                                           uint64_t* state);
qmigrate_status qmigrate_agent_encode_state(const qmigrate_agent* agent, const uint64_t* digits,
                                            size_t count, uint64_t* state);
/* "act=C" into buffer (size bytes with the terminating NUL); QMIGRATE_INVALID when too small,
 * and *needed (when not NULL) is then the size that fits. */
qmigrate_status qmigrate_agent_format_action(const qmigrate_agent* agent, uint64_t action,
                                             char* buffer, size_t size, size_t* needed);

/* allowed: NULL for all actions, else action_count bytes, non-zero = allowed. */
qmigrate_status qmigrate_agent_act(qmigrate_agent* agent, uint64_t state,
                                   const unsigned char* allowed, uint64_t* action);
qmigrate_status qmigrate_agent_greedy(qmigrate_agent* agent, uint64_t state,
                                      const unsigned char* allowed, uint64_t* action);
/* out: action_count doubles. */
qmigrate_status qmigrate_agent_probabilities(const qmigrate_agent* agent, uint64_t state,
                                             double* out, size_t count);
/* The state's action_count Q-values, valid until the agent is freed or reconfigured. */
qmigrate_status qmigrate_agent_q_row(const qmigrate_agent* agent, uint64_t state,
                                     const double** row);
qmigrate_status qmigrate_agent_learn(qmigrate_agent* agent, uint64_t state, uint64_t action,
                                     double reward, uint64_t next_state,
                                     qmigrate_transition transition);
qmigrate_status qmigrate_agent_begin_episode(qmigrate_agent* agent);
qmigrate_status qmigrate_agent_end_episode(qmigrate_agent* agent);

qmigrate_status qmigrate_agent_set_policy(qmigrate_agent* agent, qmigrate_policy policy);
qmigrate_status qmigrate_agent_set_epsilon(qmigrate_agent* agent, double epsilon);
qmigrate_status qmigrate_agent_set_alpha(qmigrate_agent* agent, double alpha);
qmigrate_status qmigrate_agent_set_gamma(qmigrate_agent* agent, double gamma);
qmigrate_status qmigrate_agent_set_temperature(qmigrate_agent* agent, double scale, double decay,
                                               double floor, int by_steps);

#ifdef __cplusplus
}
#endif

#endif /* QMIGRATE_C_API_H */
