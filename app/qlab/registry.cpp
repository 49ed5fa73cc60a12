#include "registry.h"

#include <algorithm>

namespace qlab {
namespace {

// Function-local, so that registrations from other files' static initialisers find it built.
std::vector<Experiment>& registry() {
  static std::vector<Experiment> experiments;
  return experiments;
}

}  // namespace

Registration::Registration(Experiment experiment) { registry().push_back(std::move(experiment)); }

std::vector<Experiment> registered_experiments() {
  std::vector<Experiment> out = registry();
  std::sort(out.begin(), out.end(),
            [](const Experiment& a, const Experiment& b) { return a.name < b.name; });
  return out;
}

}  // namespace qlab
