// The experiments of qlab. Each experiment file registers its subcommand with a namespace-scope
//   const qlab::Registration kRegistration{{"name", "one-line summary", setup}};
// (OpenSpiel's game registration), so that a new case study is one file and main.cpp lists
// whatever is linked in. `setup` adds the experiment's options to its subcommand and returns
// the function that runs it once the command line is parsed (an exit status).
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace qlab {

struct Experiment {
  std::string name;
  std::string summary;
  std::function<std::function<int()>(CLI::App& subcommand)> setup;
};

// The registered experiments, sorted by name.
std::vector<Experiment> registered_experiments();

struct Registration {
  explicit Registration(Experiment experiment);
};

}  // namespace qlab
