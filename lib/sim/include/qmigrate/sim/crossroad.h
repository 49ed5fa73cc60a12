// The crossroad traffic controller of the paper's Section 7.2 (Figure 5): one simulated
// crossroad observed either by the old distance sensor (schema crossroad@1) or by the new
// lane camera (schema crossroad@2), both as bundled in schemas/. docs/simulators.md gives
// the dynamics and every choice the paper leaves open.
//
// Dynamics of one step, in this order:
//   1. The light. Outside a switch, a change command makes the other lane the target and
//      starts a switch of `switch_steps` steps (this step is the first); during a switch,
//      commands have no effect. `green()` is the target lane during a switch.
//   2. The cars. No car passes during a switch. Otherwise the car on square 1 (the stop
//      line) of the green lane passes the crossroad. Then, from the front to the back, every
//      car moves one square toward the light if that square is free, so a queue advances
//      as a platoon and stopped cars queue behind each other.
//   3. Arrivals: per lane, with probability `arrival_*`, a car enters on the last square
//      (`lane_length`) if it is free, else it is turned away (counted).
//   4. Reward: minus the number of cars on the modelled squares of both lanes.
//   The episode ends (done) in the step in which the `cars_per_episode`-th car passes.
//
// Determinism: the RNG is a seeded std::mt19937_64 member; every step draws exactly two
// numbers (one per lane) whatever happens, and the draws are turned into events without
// the implementation-defined std:: distributions, so runs are identical across platforms.
// Thread safety: none; use one Crossroad per thread.
#pragma once

#include <cstdint>
#include <random>

#include "qmigrate/sim/common.h"
#include "qmigrate/sim/environment.h"

namespace qmigrate::sim {

struct CrossroadOptions {
  // Probability that a car arrives at the end of the vertical lane in a step.
  // Default: 0.3. REQUIRES: 0 <= arrival_v <= 1.
  double arrival_v = 0.3;
  // The same for the horizontal lane. Default: 0.3. REQUIRES: 0 <= arrival_h <= 1.
  double arrival_h = 0.3;
  // Squares modelled per lane, square 1 at the stop line; all of them count in the reward.
  // The camera sees the first 10, the distance sensor the first 5.
  // Default: 10. REQUIRES: 10 <= lane_length <= 63.
  int lane_length = 10;
  // Steps of orange/red after a change command (paper: 4). Default: 4. REQUIRES: 0..1000.
  int switch_steps = 4;
  // Cars that pass the crossroad in one episode (paper: 100). Default: 100. REQUIRES: >= 1.
  int cars_per_episode = 100;
  // Truncation: an episode that has run this many steps ends with truncated = true, so that a
  // policy that starves both lanes (arrival 0) cannot run forever. 0: no limit.
  // Default: 100000.
  uint64_t max_steps = 100000;
  // Seed of the RNG of the arrivals. Default: 1.
  uint64_t seed = 1;
};

enum class Lane : uint8_t { kVertical = 0, kHorizontal = 1 };

// The two bundled views of the crossroad.
enum class CrossroadSensor : uint8_t {
  kDistance,  // crossroad@1: state (dist_v 0..5, dist_h 0..5, green V|H), action cmd GV|GH|N
  kCamera,    // crossroad@2: state (occ_v 0..1023, occ_h 0..1023, green V|H), action act C|N
};

// The world state; `occupancy` bit i set: a car on square i + 1 of that lane.
struct CrossroadState {
  uint64_t occupancy[2] = {0, 0};  // indexed by Lane
  Lane green = Lane::kVertical;    // the green lane, or the target lane during a switch
  int switch_remaining = 0;        // steps of the switch still to come (0: no switch)
  uint64_t cars_passed = 0;        // in this episode
  uint64_t steps = 0;              // in this episode
};

class Crossroad {
 public:
  // Throws qmigrate::Error (kInvalid) naming the offending option.
  explicit Crossroad(const CrossroadOptions& options = {});

  // A new episode: empty lanes, vertical green, no switch, counters zero. The RNG goes on
  // (episodes of one run differ); reseed() restarts it.
  void reset();
  void reseed(uint64_t seed);

  // One step of the world. `change`: start a switch to the other lane (ignored during one).
  // REQUIRES: !done().
  StepResult step_world(bool change, CrossroadSensor view = CrossroadSensor::kCamera);
  // One step with an action index of the view's schema; the result's state is in that view.
  // crossroad@1: GV (0) and GH (1) change the light only when that lane is not already the
  // green (or target) lane, else they are no-ops like N (2). crossroad@2: C (0) changes,
  // N (1) does nothing. REQUIRES: !done(), action < action_count(view).
  StepResult step(CrossroadSensor view, uint64_t action);

  // The current observation as a state index of the view's schema.
  uint64_t observe(CrossroadSensor view) const;

  bool done() const { return done_; }
  const CrossroadState& state() const { return state_; }
  // Replaces the world state (tests, scripted scenarios); clears done. Throws Error
  // (kInvalid) when a lane has cars beyond lane_length or switch_remaining is out of range.
  void set_state(const CrossroadState& state);
  const CrossroadOptions& options() const { return options_; }
  // Cars that found the entry square occupied, since construction or reseed().
  uint64_t cars_turned_away() const { return turned_away_; }

  // Sizes of the views' schemas (crossroad@1: 72 x 3, crossroad@2: 2097152 x 2).
  static uint64_t state_count(CrossroadSensor view);
  static uint64_t action_count(CrossroadSensor view);

  // The encodings of the bundled schemas (mixed radix, first feature most significant).
  // dist_*: square 1..5 of the first car, 0 when none of squares 1..5 holds a car, that is
  // lowest_bit(occupancy & 31) in the predicate language (docs/reference.md, "Predicate language").
  static uint64_t distance_reading(uint64_t occupancy);
  static uint64_t camera_reading(uint64_t occupancy) { return occupancy & 1023u; }
  static uint64_t distance_state(uint64_t dist_v, uint64_t dist_h, Lane green);
  static uint64_t camera_state(uint64_t occ_v, uint64_t occ_h, Lane green);
  // Whether an action index of the view, taken while `green` is the green/target lane,
  // commands a change of the light.
  static bool is_change(CrossroadSensor view, uint64_t action, Lane green);

  // Action indices of the bundled schemas.
  static constexpr uint64_t kDistanceGV = 0, kDistanceGH = 1, kDistanceN = 2;
  static constexpr uint64_t kCameraC = 0, kCameraN = 1;

 private:
  CrossroadOptions options_;
  CrossroadState state_;
  std::mt19937_64 rng_;
  bool done_ = false;
  uint64_t turned_away_ = 0;
};

// One view of a crossroad as an Environment (it owns its Crossroad).
class CrossroadEnvironment final : public Environment {
 public:
  CrossroadEnvironment(const CrossroadOptions& options, CrossroadSensor view)
      : world_(options), view_(view) {}
  uint64_t state_count() const override { return Crossroad::state_count(view_); }
  uint64_t action_count() const override { return Crossroad::action_count(view_); }
  void reseed(uint64_t seed) override { world_.reseed(seed); }
  uint64_t reset() override {
    world_.reset();
    return world_.observe(view_);
  }
  StepResult step(uint64_t action) override { return world_.step(view_, action); }
  uint64_t observe() const override { return world_.observe(view_); }
  const Crossroad& world() const { return world_; }
  CrossroadSensor view() const { return view_; }

 private:
  Crossroad world_;
  CrossroadSensor view_;
};

}  // namespace qmigrate::sim
