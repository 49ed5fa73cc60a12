/* A controller in C on the installed qmigrate (qmigrate/c_api.h): the corridor of main.cpp,
 * learned, saved and restored through the C interface, plus the error paths a C caller sees. */
#include <qmigrate/c_api.h>

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define CHECK(call)                                                                            \
  do {                                                                                         \
    qmigrate_status status_ = (call);                                                          \
    if (status_ != QMIGRATE_OK) {                                                              \
      fprintf(stderr, "c consumer: %s failed: %s: %s\n", #call, qmigrate_status_name(status_), \
              qmigrate_last_error());                                                          \
      return 1;                                                                                \
    }                                                                                          \
  } while (0)

#define EXPECT(cond)                                                           \
  do {                                                                         \
    if (!(cond)) {                                                             \
      fprintf(stderr, "c consumer: expected %s (line %d)\n", #cond, __LINE__); \
      return 1;                                                                \
    }                                                                          \
  } while (0)

static const char* kSchema =
    "{\"name\": \"corridor\", \"version\": 1, \"description\": \"C consumer test\","
    " \"state\": [{\"name\": \"pos\", \"type\": \"int\", \"min\": 0, \"max\": 5}],"
    " \"action\": [{\"name\": \"move\", \"type\": \"enum\", \"values\": [\"L\", \"R\"]}]}";

/* One episode of the corridor (pos 0..5, reward -1 per step, +10 at the end). */
static int run_episode(qmigrate_agent* agent, double* reward) {
  int64_t pos = 0;
  CHECK(qmigrate_agent_begin_episode(agent));
  for (int step = 0; step < 100; ++step) {
    uint64_t s = 0, a = 0;
    const uint64_t digit = (uint64_t)pos;
    CHECK(qmigrate_agent_encode_state(agent, &digit, 1, &s));
    CHECK(qmigrate_agent_act(agent, s, NULL, &a));
    pos += a == 1 ? 1 : (pos > 0 ? -1 : 0);
    const int terminal = pos == 5;
    const uint64_t next_digit = (uint64_t)pos;
    uint64_t s2 = 0;
    CHECK(qmigrate_agent_encode_state(agent, &next_digit, 1, &s2));
    CHECK(qmigrate_agent_learn(agent, s, a, terminal ? 10.0 : -1.0, s2,
                               terminal ? QMIGRATE_TERMINAL : QMIGRATE_CONTINUES));
    if (terminal) break;
  }
  *reward = qmigrate_agent_episode_reward(agent);
  CHECK(qmigrate_agent_end_episode(agent));
  return 0;
}

static int run(const char* path) {
  qmigrate_store* store = NULL;
  qmigrate_agent* agent = NULL;
  qmigrate_agent* restored = NULL;
  qmigrate_agent_options options;
  double reward = 0, restored_reward = 0;

  CHECK(qmigrate_store_open(path, 1, &store));
  CHECK(qmigrate_store_create_table(store, kSchema, "corridor@1", 0.0, 0));
  EXPECT(qmigrate_store_create_table(store, "{", "broken", 0.0, 0) == QMIGRATE_INVALID);
  qmigrate_agent_options_default(&options);
  options.seed = 42;
  CHECK(qmigrate_agent_load(store, "corridor@1", &options, &agent));
  EXPECT(qmigrate_agent_state_count(agent) == 6 && qmigrate_agent_action_count(agent) == 2);
  for (int e = 0; e < 40; ++e) {
    if (run_episode(agent, &reward)) return 1;
  }
  CHECK(qmigrate_agent_save(agent, store, "corridor@1-c", "agent/corridor-c", 1));
  CHECK(qmigrate_agent_restore(store, "corridor@1-c", "agent/corridor-c", NULL, &restored));
  for (int e = 0; e < 20; ++e) {
    if (run_episode(agent, &reward) || run_episode(restored, &restored_reward)) return 1;
  }
  EXPECT(reward == restored_reward);
  EXPECT(qmigrate_agent_episodes(restored) == 60);

  /* Errors are statuses with a message, never a crash. */
  uint64_t action = 0;
  EXPECT(qmigrate_agent_act(agent, 6000, NULL, &action) == QMIGRATE_INVALID);
  EXPECT(strstr(qmigrate_last_error(), "out of range") != NULL);
  EXPECT(qmigrate_agent_learn(agent, 0, 7, -1.0, 1, QMIGRATE_CONTINUES) == QMIGRATE_INVALID);
  EXPECT(qmigrate_agent_learn(agent, 0, 1, NAN, 1, QMIGRATE_CONTINUES) == QMIGRATE_INVALID);
  EXPECT(qmigrate_agent_end_episode(agent) == QMIGRATE_INVALID);
  EXPECT(qmigrate_agent_set_alpha(agent, 2.0) == QMIGRATE_INVALID);
  qmigrate_agent* missing = NULL;
  EXPECT(qmigrate_agent_load(store, "no-such-table", &options, &missing) == QMIGRATE_NOT_FOUND);
  EXPECT(missing == NULL);
  EXPECT(qmigrate_agent_save(agent, store, "corridor@1-c", "agent/corridor-c", 0) ==
         QMIGRATE_EXISTS);

  /* Masks, probabilities, Q rows, action names. */
  const unsigned char only_left[2] = {1, 0};
  for (int i = 0; i < 20; ++i) {
    CHECK(qmigrate_agent_act(restored, 3, only_left, &action));
    EXPECT(action == 0);
  }
  double p[2];
  CHECK(qmigrate_agent_probabilities(restored, 0, p, 2));
  EXPECT(fabs(p[0] + p[1] - 1.0) < 1e-12);
  const double* row = NULL;
  CHECK(qmigrate_agent_q_row(restored, 0, &row));
  CHECK(qmigrate_agent_greedy(restored, 0, NULL, &action));
  EXPECT(row[action] >= row[1 - action]);
  char name[32];
  size_t needed = 0;
  CHECK(qmigrate_agent_format_action(restored, action, name, sizeof name, &needed));
  char tiny[2];
  EXPECT(qmigrate_agent_format_action(restored, action, tiny, sizeof tiny, &needed) ==
         QMIGRATE_INVALID);
  EXPECT(needed == strlen(name) + 1);

  printf("qmigrate c consumer: ok, qmigrate %s, %llu episodes, greedy at pos=0: %s\n",
         qmigrate_version(), (unsigned long long)qmigrate_agent_episodes(restored), name);
  qmigrate_agent_free(restored);
  qmigrate_agent_free(agent);
  qmigrate_store_close(store);
  return 0;
}

int main(void) {
  char dir[] = "/tmp/qmigrate-c-consumer-XXXXXX";
  if (mkdtemp(dir) == NULL) {
    perror("c consumer: mkdtemp");
    return 1;
  }
  char path[sizeof dir + 16];
  snprintf(path, sizeof path, "%s/controller.db", dir);
  const int status = run(path);
  /* The store and its WAL side files, then the directory. */
  const char* suffixes[] = {"", "-wal", "-shm"};
  for (int i = 0; i < 3; ++i) {
    char file[sizeof path + 8];
    snprintf(file, sizeof file, "%s%s", path, suffixes[i]);
    unlink(file);
  }
  rmdir(dir);
  return status;
}
