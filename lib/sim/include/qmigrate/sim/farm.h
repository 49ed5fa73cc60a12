// The harvesting robots of the paper's Example 11, Figure 1, Table 1 and Section 7.1: one farm
// world, observed and driven by three robots with different sensors and actuators. Each
// robot's MDP maps homomorphically onto the one abstract MDP of Example 11 (state: the cell
// and the crop in the gripper; actions A' = A1), so all three share its optimal Q-values.
// docs/simulators.md gives the dynamics, the choices the paper leaves open and the argument.
//
// The world: a size x size grid, x = column 1..size (west to east), y = row 1..size (south to
// north). Cells are soil, puddles, crop beds (tomato, cucumber, green or yellow watermelon;
// a bed always yields) or the goals G1 (tomatoes, at (1,size)), G2 (cucumbers, (size,size))
// and G3 (watermelons, (size,1)). The robot has a cell, a heading and a load (the crop it
// carries). Abstract actions (robot 1's, A1 = {N,S,E,W,0,P,D}):
//   N/S/E/W: move one cell (y+1, y-1, x+1, x-1); into a wall: stay, -1; into a puddle: -10;
//            else -1. Moving in or out of a puddle costs nothing more; staying in one is -1.
//   0:       nothing, -1.
//   P:       pick up: on a crop bed with an empty gripper the load becomes that crop, -1;
//            anything else is a wrong pickup, -10, nothing changes.
//   D:       drop off: with a crop on its goal cell (G1 tomato, G2 cucumber, G3 watermelon),
//            +100, the episode ends (terminal); anything else is a wrong dropoff, -10,
//            nothing changes (the crop stays in the gripper).
// Robots 2 and 3 act relative to the heading: F moves along it, B against it (heading kept),
// L/R turn left/right (-1, like 0), LF/RF turn and then move along the new heading.
// Robot 1's moves keep the heading. An episode starts on a random soil cell with a random
// heading and an empty gripper; it ends at the first delivery or after max_steps steps.
//
// Observations (state indices in the schemas of farm_schema_json, bundled for size 50 as
// schemas/robot-{1,2,3}.json):
//   robot1@1: (x, y, k)          GPS, color&weight k in {RL, GL, GH, YH, 0} of the load
//   robot2@1: (x, y, d, c)       GPS, compass d in {N, S, E, W}, B&W camera c in {SG, T, BG, 0}
//   robot3@1: (b1, b2, d, k)     beacon distances, compass, color&weight
// Beacon 1 stands at (0, 0), beacon 2 at (size+1, 0), just outside the south corners, so
// b1 = x + y and b2 = size + 1 - x + y range over 2..2*size (the paper's 2..20 for 10x10) and
// identify the cell: x = (b1 - b2 + size + 1) / 2, y = (b1 + b2 - size - 1) / 2. The other
// (b1, b2) pairs (wrong parity or off the grid) are states no robot can be in.
//
// Determinism: the layout comes from layout_seed, the episode starts from seed (both
// std::mt19937_64, without the implementation-defined std:: distributions); the dynamics are
// deterministic. Thread safety: none; a const Farm (layout, model, encodings) may be shared.
#pragma once

#include <cstdint>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "qmigrate/sim/common.h"
#include "qmigrate/sim/environment.h"

namespace qmigrate::sim {

struct FarmOptions {
  // Cells per side. Default: 50 (the paper's experiment). REQUIRES: 3 <= size <= 200.
  int size = 50;
  // Crop beds of each kind (watermelon beds alternate green, yellow).
  // Default: 10. REQUIRES: >= 1 and 3 * crops_per_kind + 4 <= size * size.
  int crops_per_kind = 10;
  // Fraction of the cells that are neither goals nor beds that become puddles (rounded to
  // nearest). Default: 0.1. REQUIRES: 0 <= puddle_density and at least one soil cell remains.
  double puddle_density = 0.1;
  // Seed of the layout (beds and puddles): runs with the same layout_seed share the farm.
  // Default: 1.
  uint64_t layout_seed = 1;
  // Seed of the episode starts. Default: 1.
  uint64_t seed = 1;
  // Truncation: an episode that has run this many steps ends with truncated = true.
  // 0: no limit. Default: 10000.
  uint64_t max_steps = 10000;
};

enum class Robot : uint8_t { k1 = 1, k2 = 2, k3 = 3 };

// Values in the order of the schemas' enums.
enum class Heading : uint8_t { kNorth = 0, kSouth = 1, kEast = 2, kWest = 3 };  // d
enum class Load : uint8_t {  // the color&weight reading k
  kTomato = 0,               // RL
  kCucumber = 1,             // GL
  kGreenWatermelon = 2,      // GH
  kYellowWatermelon = 3,     // YH
  kNone = 4,                 // 0
};
enum class CameraReading : uint8_t { kSmallGlobe = 0, kRod = 1, kBigGlobe = 2, kNothing = 3 };  // c
enum class Crop : uint8_t { kTomato = 0, kCucumber = 1, kWatermelon = 2 };
// The abstract actions A' = A1, in the order of robot 1's schema.
enum class FarmAction : uint8_t {
  kNorth = 0,
  kSouth = 1,
  kEast = 2,
  kWest = 3,
  kNothing = 4,
  kPickup = 5,
  kDropoff = 6
};
// Robot 2's and 3's actions, in the order of their schemas.
enum class RelativeAction : uint8_t {
  kForward = 0,
  kBackward = 1,
  kLeft = 2,
  kRight = 3,
  kLeftForward = 4,
  kRightForward = 5,
  kNothing = 6,
  kPickup = 7,
  kDropoff = 8
};
enum class Cell : uint8_t {
  kSoil,
  kPuddle,
  kTomato,
  kCucumber,
  kGreenWatermelon,
  kYellowWatermelon,
  kGoalTomato,
  kGoalCucumber,
  kGoalWatermelon
};

struct Position {
  int x = 1;  // column 1..size
  int y = 1;  // row 1..size
  bool operator==(const Position&) const = default;
};

struct FarmState {
  Position position;
  Heading heading = Heading::kNorth;
  Load load = Load::kNone;
  uint64_t steps = 0;  // in this episode
};

// What a robot's action does in the world: an abstract action and the heading afterwards.
struct WorldAction {
  FarmAction action = FarmAction::kNothing;
  Heading heading = Heading::kNorth;
};

// Table 1 and the relative moves.
Crop crop_of(Load load);                  // REQUIRES: load != kNone
CameraReading camera_reading(Load load);  // the B&W camera's view of a load
Heading turn_left(Heading heading);
Heading turn_right(Heading heading);
Heading opposite(Heading heading);
// Robot r's action index, taken with this heading, as an abstract action and new heading.
// REQUIRES: action < Farm::action_count(robot).
WorldAction world_action(Robot robot, Heading heading, uint64_t action);

class Farm {
 public:
  // Builds the layout. Throws qmigrate::Error (kInvalid) naming the offending option.
  explicit Farm(const FarmOptions& options = {});

  const FarmOptions& options() const { return options_; }
  int size() const { return options_.size; }
  Cell cell(Position p) const;     // REQUIRES: p on the grid
  Position goal(Crop crop) const;  // G1, G2, G3
  Position beacon(int i) const;    // i = 1 or 2

  // A new episode: a random soil cell, a random heading, an empty gripper.
  void reset();
  void reseed(uint64_t seed);
  // One step with robot r's action index; the result's state is robot r's observation.
  // REQUIRES: !done(), action < action_count(r).
  StepResult step(Robot robot, uint64_t action);
  // One step of the world with an abstract action, ending with `heading`.
  StepResult step_world(WorldAction action, Robot view = Robot::k1);
  bool done() const { return done_; }
  const FarmState& state() const { return state_; }
  // Replaces the world state; clears done. Throws Error (kInvalid) when off the grid.
  void set_state(const FarmState& state);

  // Robot r's observation of the current state / of any world state.
  uint64_t observe(Robot robot) const { return encode(robot, state_); }
  uint64_t encode(Robot robot, const FarmState& state) const;
  // A world state that robot r observes as `state` (heading North for robot 1, a green
  // watermelon for the camera's BG), or nullopt for robot 3's (b1, b2) pairs that are no cell.
  std::optional<FarmState> decode(Robot robot, uint64_t state) const;

  // The tabular model of robot r's MDP, for value iteration: the farm is deterministic, so a
  // (state, action) pair has exactly one outcome, with probability 1. For a state that decode
  // rejects, the outcome is terminal with reward 0 (it is unreachable anyway).
  Transition transition(Robot robot, uint64_t state, uint64_t action) const;

  uint64_t state_count(Robot robot) const;
  static uint64_t action_count(Robot robot);  // 7, 9, 9
  // This farm's schema of robot r (farm_schema_json(r, size())).
  std::string schema_json(Robot robot) const;

 private:
  struct Outcome {
    FarmState state;
    double reward;
    bool terminal;
  };
  Outcome apply(const FarmState& from, WorldAction action) const;

  FarmOptions options_;
  std::vector<Cell> cells_;  // index (y - 1) * size + (x - 1)
  std::vector<Position> soil_;
  FarmState state_;
  std::mt19937_64 rng_;
  bool done_ = false;
};

// Schema JSON text (docs/reference.md, "Feature schemas") of robot r on a size x size farm: name
// "robot1".."robot3", version 1. For size 50 it is the content of schemas/robot-{1,2,3}.json.
std::string farm_schema_json(Robot robot, int size);
// Relation JSON text (docs/reference.md, "Relations") from robot 1 or 2 to robot 3 on a size x size
// farm; for size 50 the content of migrations/robot-{1,2}-to-3.json. REQUIRES: from is k1 or k2.
std::string farm_relation_json(Robot from, int size);

// One robot's view of a farm as an Environment (it owns its Farm).
class FarmEnvironment final : public Environment {
 public:
  FarmEnvironment(const FarmOptions& options, Robot robot) : world_(options), robot_(robot) {}
  uint64_t state_count() const override { return world_.state_count(robot_); }
  uint64_t action_count() const override { return Farm::action_count(robot_); }
  void reseed(uint64_t seed) override { world_.reseed(seed); }
  uint64_t reset() override {
    world_.reset();
    return world_.observe(robot_);
  }
  StepResult step(uint64_t action) override { return world_.step(robot_, action); }
  uint64_t observe() const override { return world_.observe(robot_); }
  const Farm& world() const { return world_; }
  Robot robot() const { return robot_; }

 private:
  Farm world_;
  Robot robot_;
};

// The optimal undiscounted values of robot r's MDP (value_iteration.h), per state index of
// its schema: the optimal expected return from there.
std::vector<double> optimal_values(const Farm& farm, Robot robot);

}  // namespace qmigrate::sim
