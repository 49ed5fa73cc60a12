// The farm harvesting robots (paper Example 11, Figure 1, Table 1, Section 7.1); see farm.h.
#include "qmigrate/sim/farm.h"

#include <cassert>
#include <cmath>
#include <utility>

#include "qmigrate/error.h"
#include "qmigrate/sim/value_iteration.h"
#include "random.h"

namespace qmigrate::sim {
namespace {

constexpr double kStepReward = -1.0;      // eq. (22): taking an action
constexpr double kPenaltyReward = -10.0;  // eq. (22): entering a puddle, wrong pickup/dropoff
constexpr double kGoalReward = 100.0;     // eq. (22): reaching the goal (a right dropoff)

constexpr uint64_t kHeadings = 4;
constexpr uint64_t kLoads = 5;    // k: RL, GL, GH, YH, 0
constexpr uint64_t kCameras = 4;  // c: SG, T, BG, 0

[[noreturn]] void invalid(const std::string& what) {
  throw Error(Error::Kind::kInvalid, "farm options: " + what);
}

uint64_t beacon_range(int size) { return uint64_t(2 * size - 1); }  // b in 2..2*size

bool is_bed(Cell c) {
  return c == Cell::kTomato || c == Cell::kCucumber || c == Cell::kGreenWatermelon ||
         c == Cell::kYellowWatermelon;
}

Load load_of_bed(Cell c) {
  switch (c) {
    case Cell::kTomato:
      return Load::kTomato;
    case Cell::kCucumber:
      return Load::kCucumber;
    case Cell::kGreenWatermelon:
      return Load::kGreenWatermelon;
    default:
      return Load::kYellowWatermelon;
  }
}

Cell goal_cell(Crop crop) {
  switch (crop) {
    case Crop::kTomato:
      return Cell::kGoalTomato;
    case Crop::kCucumber:
      return Cell::kGoalCucumber;
    default:
      return Cell::kGoalWatermelon;
  }
}

}  // namespace

Crop crop_of(Load load) {
  assert(load != Load::kNone);
  switch (load) {
    case Load::kTomato:
      return Crop::kTomato;
    case Load::kCucumber:
      return Crop::kCucumber;
    default:
      return Crop::kWatermelon;
  }
}

CameraReading camera_reading(Load load) {
  switch (load) {
    case Load::kTomato:
      return CameraReading::kSmallGlobe;
    case Load::kCucumber:
      return CameraReading::kRod;
    case Load::kGreenWatermelon:
    case Load::kYellowWatermelon:
      return CameraReading::kBigGlobe;
    default:
      return CameraReading::kNothing;
  }
}

Heading turn_left(Heading h) {
  switch (h) {
    case Heading::kNorth:
      return Heading::kWest;
    case Heading::kWest:
      return Heading::kSouth;
    case Heading::kSouth:
      return Heading::kEast;
    default:
      return Heading::kNorth;
  }
}

Heading turn_right(Heading h) {
  switch (h) {
    case Heading::kNorth:
      return Heading::kEast;
    case Heading::kEast:
      return Heading::kSouth;
    case Heading::kSouth:
      return Heading::kWest;
    default:
      return Heading::kNorth;
  }
}

Heading opposite(Heading h) { return turn_left(turn_left(h)); }

WorldAction world_action(Robot robot, Heading heading, uint64_t action) {
  assert(action < Farm::action_count(robot));
  if (robot == Robot::k1) return {FarmAction(action), heading};
  // The headings N, S, E, W and the moves N, S, E, W have the same positions.
  auto move = [](Heading h) { return FarmAction(uint8_t(h)); };
  switch (RelativeAction(action)) {
    case RelativeAction::kForward:
      return {move(heading), heading};
    case RelativeAction::kBackward:
      return {move(opposite(heading)), heading};
    case RelativeAction::kLeft:
      return {FarmAction::kNothing, turn_left(heading)};
    case RelativeAction::kRight:
      return {FarmAction::kNothing, turn_right(heading)};
    case RelativeAction::kLeftForward:
      return {move(turn_left(heading)), turn_left(heading)};
    case RelativeAction::kRightForward:
      return {move(turn_right(heading)), turn_right(heading)};
    case RelativeAction::kNothing:
      return {FarmAction::kNothing, heading};
    case RelativeAction::kPickup:
      return {FarmAction::kPickup, heading};
    case RelativeAction::kDropoff:
      return {FarmAction::kDropoff, heading};
  }
  return {FarmAction::kNothing, heading};
}

Farm::Farm(const FarmOptions& options) : options_(options), rng_(options.seed) {
  const int n = options_.size;
  if (n < 3 || n > 200) invalid("size must be in 3..200, got " + std::to_string(n));
  const int64_t cells = int64_t(n) * n;
  if (options_.crops_per_kind < 1 || 3 * int64_t(options_.crops_per_kind) + 4 > cells)
    invalid("crops_per_kind must be in 1.." + std::to_string((cells - 4) / 3) + " for size " +
            std::to_string(n) + ", got " + std::to_string(options_.crops_per_kind));
  const int64_t free_cells = cells - 3 - 3 * int64_t(options_.crops_per_kind);
  if (!(options_.puddle_density >= 0.0 && options_.puddle_density <= 1.0))
    invalid("puddle_density must be in [0, 1], got " + std::to_string(options_.puddle_density));
  const auto puddles = int64_t(std::llround(options_.puddle_density * double(free_cells)));
  if (puddles >= free_cells)
    invalid("puddle_density " + std::to_string(options_.puddle_density) +
            " leaves no soil cell to start on");

  cells_.assign(size_t(cells), Cell::kSoil);
  auto at = [&](Position p) -> Cell& { return cells_[size_t((p.y - 1) * n + (p.x - 1))]; };
  at(goal(Crop::kTomato)) = Cell::kGoalTomato;
  at(goal(Crop::kCucumber)) = Cell::kGoalCucumber;
  at(goal(Crop::kWatermelon)) = Cell::kGoalWatermelon;
  std::vector<Position> open;
  for (int y = 1; y <= n; ++y)
    for (int x = 1; x <= n; ++x)
      if (at({x, y}) == Cell::kSoil) open.push_back({x, y});
  // A Fisher-Yates shuffle; the first cells become beds, the next ones puddles.
  std::mt19937_64 layout_rng(options_.layout_seed);
  for (size_t i = open.size(); i > 1; --i)
    std::swap(open[i - 1], open[detail::uniform_below(layout_rng, i)]);
  size_t next = 0;
  for (int i = 0; i < options_.crops_per_kind; ++i) {
    at(open[next++]) = Cell::kTomato;
    at(open[next++]) = Cell::kCucumber;
    at(open[next++]) = i % 2 == 0 ? Cell::kGreenWatermelon : Cell::kYellowWatermelon;
  }
  for (int64_t i = 0; i < puddles; ++i) at(open[next++]) = Cell::kPuddle;
  soil_.assign(open.begin() + ptrdiff_t(next), open.end());
  reset();
}

Cell Farm::cell(Position p) const {
  assert(p.x >= 1 && p.x <= size() && p.y >= 1 && p.y <= size());
  return cells_[size_t((p.y - 1) * size() + (p.x - 1))];
}

Position Farm::goal(Crop crop) const {
  switch (crop) {
    case Crop::kTomato:
      return {1, size()};
    case Crop::kCucumber:
      return {size(), size()};
    default:
      return {size(), 1};
  }
}

Position Farm::beacon(int i) const {
  assert(i == 1 || i == 2);
  return i == 1 ? Position{0, 0} : Position{size() + 1, 0};
}

void Farm::reset() {
  state_ = FarmState{};
  state_.position = soil_[detail::uniform_below(rng_, soil_.size())];
  state_.heading = Heading(detail::uniform_below(rng_, kHeadings));
  state_.load = Load::kNone;
  done_ = false;
}

void Farm::reseed(uint64_t seed) { rng_.seed(seed); }

void Farm::set_state(const FarmState& state) {
  const Position p = state.position;
  if (p.x < 1 || p.x > size() || p.y < 1 || p.y > size())
    throw Error(Error::Kind::kInvalid, "farm state: position (" + std::to_string(p.x) + ", " +
                                           std::to_string(p.y) + ") is off the grid");
  if (uint8_t(state.heading) >= kHeadings || uint8_t(state.load) >= kLoads)
    throw Error(Error::Kind::kInvalid, "farm state: heading or load out of range");
  state_ = state;
  done_ = false;
}

Farm::Outcome Farm::apply(const FarmState& from, WorldAction action) const {
  Outcome out{from, kStepReward, false};
  out.state.heading = action.heading;
  ++out.state.steps;
  const Cell here = cell(from.position);
  switch (action.action) {
    case FarmAction::kNorth:
    case FarmAction::kSouth:
    case FarmAction::kEast:
    case FarmAction::kWest: {
      static constexpr int kDx[] = {0, 0, 1, -1};
      static constexpr int kDy[] = {1, -1, 0, 0};
      const Position to{from.position.x + kDx[size_t(action.action)],
                        from.position.y + kDy[size_t(action.action)]};
      if (to.x < 1 || to.x > size() || to.y < 1 || to.y > size()) break;  // a wall: stay
      out.state.position = to;
      if (cell(to) == Cell::kPuddle) out.reward = kPenaltyReward;
      break;
    }
    case FarmAction::kNothing:
      break;
    case FarmAction::kPickup:
      if (from.load == Load::kNone && is_bed(here)) {
        out.state.load = load_of_bed(here);
      } else {
        out.reward = kPenaltyReward;
      }
      break;
    case FarmAction::kDropoff:
      if (from.load != Load::kNone && here == goal_cell(crop_of(from.load))) {
        out.state.load = Load::kNone;
        out.reward = kGoalReward;
        out.terminal = true;
      } else {
        out.reward = kPenaltyReward;
      }
      break;
  }
  return out;
}

StepResult Farm::step_world(WorldAction action, Robot view) {
  assert(!done_);
  const Outcome out = apply(state_, action);
  state_ = out.state;
  StepResult result;
  result.state = observe(view);
  result.reward = out.reward;
  if (out.terminal) {
    result.done = true;
  } else if (options_.max_steps != 0 && state_.steps >= options_.max_steps) {
    result.done = true;
    result.truncated = true;
  }
  done_ = result.done;
  return result;
}

StepResult Farm::step(Robot robot, uint64_t action) {
  return step_world(world_action(robot, state_.heading, action), robot);
}

uint64_t Farm::encode(Robot robot, const FarmState& s) const {
  const auto n = uint64_t(size());
  const auto x = uint64_t(s.position.x - 1), y = uint64_t(s.position.y - 1);
  const auto d = uint64_t(s.heading), k = uint64_t(s.load);
  switch (robot) {
    case Robot::k1:
      return (x * n + y) * kLoads + k;
    case Robot::k2:
      return ((x * n + y) * kHeadings + d) * kCameras + uint64_t(camera_reading(s.load));
    case Robot::k3: {
      // b1 = x + y and b2 = size + 1 - x + y (1-based x, y); digits are b - 2.
      const uint64_t b1 = x + y, b2 = n - 1 - x + y;
      return ((b1 * beacon_range(size()) + b2) * kHeadings + d) * kLoads + k;
    }
  }
  return 0;
}

std::optional<FarmState> Farm::decode(Robot robot, uint64_t index) const {
  assert(index < state_count(robot));
  const auto n = int64_t(size());
  FarmState s;
  switch (robot) {
    case Robot::k1: {
      s.load = Load(index % kLoads);
      const auto cell_index = int64_t(index / kLoads);
      s.position = {int(cell_index / n + 1), int(cell_index % n + 1)};
      return s;
    }
    case Robot::k2: {
      const auto c = CameraReading(index % kCameras);
      index /= kCameras;
      s.heading = Heading(index % kHeadings);
      const auto cell_index = int64_t(index / kHeadings);
      s.position = {int(cell_index / n + 1), int(cell_index % n + 1)};
      s.load = c == CameraReading::kSmallGlobe ? Load::kTomato
               : c == CameraReading::kRod      ? Load::kCucumber
               : c == CameraReading::kBigGlobe ? Load::kGreenWatermelon
                                               : Load::kNone;
      return s;
    }
    case Robot::k3: {
      s.load = Load(index % kLoads);
      index /= kLoads;
      s.heading = Heading(index % kHeadings);
      index /= kHeadings;
      const auto b2 = int64_t(index % beacon_range(size())) + 2;
      const auto b1 = int64_t(index / beacon_range(size())) + 2;
      const int64_t twice_x = b1 - b2 + n + 1, twice_y = b1 + b2 - n - 1;
      if (twice_x % 2 != 0 || twice_y % 2 != 0) return std::nullopt;
      const int64_t x = twice_x / 2, y = twice_y / 2;
      if (x < 1 || x > n || y < 1 || y > n) return std::nullopt;
      s.position = {int(x), int(y)};
      return s;
    }
  }
  return std::nullopt;
}

Transition Farm::transition(Robot robot, uint64_t state, uint64_t action) const {
  const std::optional<FarmState> from = decode(robot, state);
  if (!from) return {1.0, state, 0.0, true};
  const Outcome out = apply(*from, world_action(robot, from->heading, action));
  return {1.0, encode(robot, out.state), out.reward, out.terminal};
}

uint64_t Farm::state_count(Robot robot) const {
  const auto cells = uint64_t(size()) * uint64_t(size());
  switch (robot) {
    case Robot::k1:
      return cells * kLoads;
    case Robot::k2:
      return cells * kHeadings * kCameras;
    case Robot::k3:
      return beacon_range(size()) * beacon_range(size()) * kHeadings * kLoads;
  }
  return 0;
}

uint64_t Farm::action_count(Robot robot) { return robot == Robot::k1 ? 7 : 9; }

std::string Farm::schema_json(Robot robot) const { return farm_schema_json(robot, size()); }

std::vector<double> optimal_values(const Farm& farm, Robot robot) {
  return optimal_values(farm.state_count(robot), Farm::action_count(robot),
                        [&](uint64_t s, uint64_t a, std::vector<Transition>& out) {
                          out.push_back(farm.transition(robot, s, a));
                        });
}

}  // namespace qmigrate::sim
