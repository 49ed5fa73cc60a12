// The crossroad traffic controller (paper Section 7.2, Figure 5); see crossroad.h.
#include "qmigrate/sim/crossroad.h"

#include <bit>
#include <cassert>
#include <string>

#include "qmigrate/error.h"
#include "random.h"

namespace qmigrate::sim {
namespace {

[[noreturn]] void invalid(const std::string& what) {
  throw Error(Error::Kind::kInvalid, "crossroad options: " + what);
}

void validate(const CrossroadOptions& o) {
  // The negated comparisons also reject NaN.
  if (!(o.arrival_v >= 0.0 && o.arrival_v <= 1.0))
    invalid("arrival_v must be a probability in [0, 1], got " + std::to_string(o.arrival_v));
  if (!(o.arrival_h >= 0.0 && o.arrival_h <= 1.0))
    invalid("arrival_h must be a probability in [0, 1], got " + std::to_string(o.arrival_h));
  if (o.lane_length < 10 || o.lane_length > 63)
    invalid("lane_length must be in 10..63 (the camera sees 10 squares), got " +
            std::to_string(o.lane_length));
  if (o.switch_steps < 0 || o.switch_steps > 1000)
    invalid("switch_steps must be in 0..1000, got " + std::to_string(o.switch_steps));
  if (o.cars_per_episode < 1)
    invalid("cars_per_episode must be at least 1, got " + std::to_string(o.cars_per_episode));
}

Lane other(Lane lane) { return lane == Lane::kVertical ? Lane::kHorizontal : Lane::kVertical; }

// Moves one lane's cars; returns whether a car passed the crossroad.
bool advance(uint64_t& occupancy, bool green, int lane_length) {
  bool passed = false;
  if (green && (occupancy & 1u)) {
    occupancy &= ~uint64_t{1};
    passed = true;
  }
  // Front to back: a car moves into a square freed in this very step, so a platoon flows.
  for (int i = 1; i < lane_length; ++i) {
    const uint64_t here = uint64_t{1} << i;
    if ((occupancy & here) && !(occupancy & (here >> 1))) occupancy ^= here | (here >> 1);
  }
  return passed;
}

}  // namespace

Crossroad::Crossroad(const CrossroadOptions& options) : options_(options), rng_(options.seed) {
  validate(options_);
}

void Crossroad::reset() {
  state_ = CrossroadState{};
  done_ = false;
}

void Crossroad::reseed(uint64_t seed) {
  rng_.seed(seed);
  turned_away_ = 0;
}

void Crossroad::set_state(const CrossroadState& state) {
  const uint64_t lane_mask = (uint64_t{1} << options_.lane_length) - 1;
  for (uint64_t occupancy : state.occupancy) {
    if (occupancy & ~lane_mask)
      throw Error(Error::Kind::kInvalid,
                  "crossroad state: a car beyond square " + std::to_string(options_.lane_length));
  }
  if (state.switch_remaining < 0 || state.switch_remaining > options_.switch_steps)
    throw Error(Error::Kind::kInvalid, "crossroad state: switch_remaining must be in 0.." +
                                           std::to_string(options_.switch_steps));
  state_ = state;
  done_ = false;
}

StepResult Crossroad::step_world(bool change, CrossroadSensor view) {
  assert(!done_);
  CrossroadState& s = state_;
  // 1. The light: a command outside a switch starts one; inside, commands have no effect.
  if (s.switch_remaining == 0 && change && options_.switch_steps > 0) {
    s.green = other(s.green);
    s.switch_remaining = options_.switch_steps;
  } else if (s.switch_remaining == 0 && change) {
    s.green = other(s.green);  // switch_steps == 0: an instant switch
  }
  const bool switching = s.switch_remaining > 0;
  // 2. The cars.
  for (Lane lane : {Lane::kVertical, Lane::kHorizontal}) {
    const bool green = !switching && s.green == lane;
    if (advance(s.occupancy[size_t(lane)], green, options_.lane_length)) ++s.cars_passed;
  }
  if (switching) --s.switch_remaining;
  // 3. Arrivals: always two draws, so the random stream does not depend on the policy.
  const uint64_t entry = uint64_t{1} << (options_.lane_length - 1);
  const double rates[2] = {options_.arrival_v, options_.arrival_h};
  for (size_t lane = 0; lane < 2; ++lane) {
    if (!detail::bernoulli(rng_, rates[lane])) continue;
    if (s.occupancy[lane] & entry) {
      ++turned_away_;
    } else {
      s.occupancy[lane] |= entry;
    }
  }
  ++s.steps;
  // 4. The reward and the end of the episode.
  StepResult result;
  result.reward = -double(std::popcount(s.occupancy[0]) + std::popcount(s.occupancy[1]));
  result.state = observe(view);
  if (s.cars_passed >= uint64_t(options_.cars_per_episode)) {
    result.done = true;
  } else if (options_.max_steps != 0 && s.steps >= options_.max_steps) {
    result.done = true;
    result.truncated = true;
  }
  done_ = result.done;
  return result;
}

StepResult Crossroad::step(CrossroadSensor view, uint64_t action) {
  assert(action < action_count(view));
  return step_world(is_change(view, action, state_.green), view);
}

uint64_t Crossroad::observe(CrossroadSensor view) const {
  const uint64_t v = state_.occupancy[size_t(Lane::kVertical)];
  const uint64_t h = state_.occupancy[size_t(Lane::kHorizontal)];
  if (view == CrossroadSensor::kDistance)
    return distance_state(distance_reading(v), distance_reading(h), state_.green);
  return camera_state(camera_reading(v), camera_reading(h), state_.green);
}

uint64_t Crossroad::state_count(CrossroadSensor view) {
  return view == CrossroadSensor::kDistance ? 6 * 6 * 2 : 1024 * 1024 * 2;
}

uint64_t Crossroad::action_count(CrossroadSensor view) {
  return view == CrossroadSensor::kDistance ? 3 : 2;
}

uint64_t Crossroad::distance_reading(uint64_t occupancy) {
  const uint64_t first5 = occupancy & 31u;
  return first5 == 0 ? 0 : uint64_t(std::countr_zero(first5)) + 1;
}

uint64_t Crossroad::distance_state(uint64_t dist_v, uint64_t dist_h, Lane green) {
  assert(dist_v <= 5 && dist_h <= 5);
  return (dist_v * 6 + dist_h) * 2 + uint64_t(green);
}

uint64_t Crossroad::camera_state(uint64_t occ_v, uint64_t occ_h, Lane green) {
  assert(occ_v < 1024 && occ_h < 1024);
  return (occ_v * 1024 + occ_h) * 2 + uint64_t(green);
}

bool Crossroad::is_change(CrossroadSensor view, uint64_t action, Lane green) {
  if (view == CrossroadSensor::kCamera) return action == kCameraC;
  if (action == kDistanceGV) return green != Lane::kVertical;
  if (action == kDistanceGH) return green != Lane::kHorizontal;
  return false;
}

}  // namespace qmigrate::sim
