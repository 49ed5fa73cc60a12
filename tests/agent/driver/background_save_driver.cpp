// A control loop that learns and saves in the background without end, for the kill -9 test
// (tests/agent/background_save_test.cpp): after every finished save it prints "saved STEPS".
//   background_save_driver STORE
#include <cstdint>
#include <cstdio>
#include <random>

#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/schema.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: background_save_driver STORE\n");
    return 2;
  }
  try {
    // 2^20 pairs of incompressible values: 8 MiB of q per save, so that a kill lands mid-write.
    qmigrate::QTable table;
    table.schema = qmigrate::Schema::from_json(
        R"({"name":"grid","version":1,
            "state":[{"name":"x","type":"int","min":0,"max":1023},
                     {"name":"y","type":"int","min":0,"max":511}],
            "action":[{"name":"move","type":"enum","values":["L","R"]}]})",
        "driver schema");
    std::mt19937_64 rng(7);
    table.q.resize(table.schema.pair_count());
    for (double& q : table.q) q = static_cast<double>(rng() >> 11) * 0x1.0p-53;
    qmigrate::Agent agent = qmigrate::Agent::create(std::move(table), {}, "grid@1");
    qmigrate::BackgroundSaver saver(argv[1]);
    const uint64_t states = agent.state_count();
    uint64_t s = 0;
    uint64_t saved_steps = 0;
    for (;;) {
      for (int i = 0; i < 1000; ++i) {
        const uint64_t a = agent.act(s);
        const uint64_t s2 = rng() % states;
        agent.learn(s, a, -1.0, s2, false);
        s = s2;
      }
      if (!saver.busy()) {
        saver.wait();  // the previous save, finished: report it
        if (saved_steps > 0)
          std::printf("saved %llu\n", static_cast<unsigned long long>(saved_steps));
        std::fflush(stdout);
        saved_steps = agent.steps();
        saver.start(agent, "trained", "learner", {.replace = true});
      }
    }
  } catch (const qmigrate::Error& e) {
    std::fprintf(stderr, "background_save_driver: %s\n", e.what());
    return 1;
  }
}
