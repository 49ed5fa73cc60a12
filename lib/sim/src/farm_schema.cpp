// The farm robots' schemas and relations to robot 3 (docs/reference.md, "Feature schemas",
// "Relations"), as text for any farm size; for size 50 they are the bundled files (tests/sim checks
// it).
#include <cassert>
#include <string>

#include "qmigrate/sim/farm.h"

namespace qmigrate::sim {
namespace {

std::string int_feature(const std::string& name, int min, int max, const std::string& doc) {
  return "    {\"name\": \"" + name + "\", \"type\": \"int\", \"min\": " + std::to_string(min) +
         ", \"max\": " + std::to_string(max) + ", \"doc\": \"" + doc + "\"}";
}

std::string enum_feature(const std::string& name, const std::string& values,
                         const std::string& doc) {
  return "    {\"name\": \"" + name + "\", \"type\": \"enum\", \"values\": [" + values +
         "], \"doc\": \"" + doc + "\"}";
}

const char* const kLoadValues = R"("RL", "GL", "GH", "YH", "0")";
const char* const kLoadDoc =
    "color&weight sensor on the crop in the gripper (Table 1): RL tomato, GL cucumber, "
    "GH or YH watermelon (green or yellow), 0 nothing";
const char* const kHeadingValues = R"("N", "S", "E", "W")";
const char* const kHeadingDoc = "compass: the heading";
const char* const kRelativeValues = R"("F", "B", "L", "R", "LF", "RF", "0", "P", "D")";
const char* const kRelativeDoc =
    "F/B: move one cell along/against the heading; L/R: turn left/right; LF/RF: turn, then "
    "move along the new heading; 0: nothing; P: pick up the crop of this cell; D: drop off";

std::string schema(const std::string& name, const std::string& description,
                   const std::string& state, const std::string& action) {
  return "{\n  \"name\": \"" + name + "\",\n  \"version\": 1,\n  \"description\": \"" +
         description + "\",\n  \"state\": [\n" + state + "\n  ],\n  \"action\": [\n" + action +
         "\n  ]\n}\n";
}

// x, y (robot 1 or 2) <-> b1, b2 (robot 3): beacon 1 at (0, 0), beacon 2 at (size + 1, 0).
std::string position_rule(int size) {
  return "    {\"old\": [\"x\", \"y\"], \"where\": \"new.b1 == old.x + old.y && new.b2 == " +
         std::to_string(size + 1) + " - old.x + old.y\"}";
}

}  // namespace

std::string farm_schema_json(Robot robot, int size) {
  const std::string n = std::to_string(size);
  const std::string farm = " on a " + n + "x" + n + " farm";
  const std::string gps = int_feature("x", 1, size, "GPS: column, 1 = west edge") + ",\n" +
                          int_feature("y", 1, size, "GPS: row, 1 = south edge");
  switch (robot) {
    case Robot::k1:
      return schema("robot1",
                    "Harvesting robot 1 (paper Example 11, Figure 1)" + farm +
                        ": GPS and color&weight sensor, absolute moves",
                    gps + ",\n" + enum_feature("k", kLoadValues, kLoadDoc),
                    enum_feature("act", R"("N", "S", "E", "W", "0", "P", "D")",
                                 "N/S/E/W: move one cell north (y+1), south, east (x+1), west; 0: "
                                 "nothing; P: pick up the crop of this cell; D: drop off"));
    case Robot::k2:
      return schema(
          "robot2",
          "Harvesting robot 2 (paper Example 11, Figure 1)" + farm +
              ": GPS, compass and B&W camera, moves relative to the heading",
          gps + ",\n" + enum_feature("d", kHeadingValues, kHeadingDoc) + ",\n" +
              enum_feature("c", R"("SG", "T", "BG", "0")",
                           "B&W camera on the crop in the gripper (Table 1): SG small globe "
                           "(tomato), T rod (cucumber), BG big globe (watermelon), 0 nothing"),
          enum_feature("act", kRelativeValues, kRelativeDoc));
    case Robot::k3: {
      const std::string beacons = "; beacon 1 at (x, y) = (0, 0), beacon 2 at (" +
                                  std::to_string(size + 1) +
                                  ", 0): b1 = x + y, b2 = " + std::to_string(size + 1) +
                                  " - x + y; pairs of the wrong parity or off the grid never occur";
      return schema(
          "robot3",
          "Harvesting robot 3 (paper Example 11, Figure 1)" + farm +
              ": beacon distances, compass and color&weight sensor, moves relative to the "
              "heading",
          int_feature("b1", 2, 2 * size, "1-norm distance to beacon 1" + beacons) + ",\n" +
              int_feature("b2", 2, 2 * size, "1-norm distance to beacon 2") + ",\n" +
              enum_feature("d", kHeadingValues, kHeadingDoc) + ",\n" +
              enum_feature("k", kLoadValues, kLoadDoc),
          enum_feature("act", kRelativeValues, kRelativeDoc));
    }
  }
  return {};
}

std::string farm_relation_json(Robot from, int size) {
  assert(from == Robot::k1 || from == Robot::k2);
  const std::string head = "{\n  \"from\": \"robot" + std::to_string(int(from)) +
                           "@1\",\n  \"to\": \"robot3@1\",\n  \"description\": \"";
  if (from == Robot::k1) {
    return head +
           "GPS -> beacon distances through the beacon geometry, the same color&weight "
           "sensor, absolute moves -> moves relative to the compass heading (exact)\",\n"
           "  \"rules\": [\n" +
           position_rule(size) +
           ",\n"
           "    {\"old\": \"k\", \"same\": \"k\"},\n"
           "    {\"old\": \"act\", \"where\": \""
           "new.act == 'F' ? old.act == new.d : "
           "new.act == 'B' ? old.act == (new.d == 'N' ? 'S' : new.d == 'S' ? 'N' : "
           "new.d == 'E' ? 'W' : 'E') : "
           "new.act == 'LF' ? old.act == (new.d == 'N' ? 'W' : new.d == 'W' ? 'S' : "
           "new.d == 'S' ? 'E' : 'N') : "
           "new.act == 'RF' ? old.act == (new.d == 'N' ? 'E' : new.d == 'E' ? 'S' : "
           "new.d == 'S' ? 'W' : 'N') : "
           "new.act == 'P' ? old.act == 'P' : "
           "new.act == 'D' ? old.act == 'D' : "
           "old.act == '0'\"}\n"
           "  ]\n}\n";
  }
  return head +
         "GPS -> beacon distances through the beacon geometry, the same compass and actuators; "
         "of the crop sensors only 'nothing' is known to agree (Example 12)\",\n"
         "  \"rules\": [\n" +
         position_rule(size) +
         ",\n"
         "    {\"old\": \"d\", \"same\": \"d\"},\n"
         "    {\"old\": \"c\", \"where\": \"(old.c == '0') == (new.k == '0')\"},\n"
         "    {\"old\": \"act\", \"same\": \"act\"}\n"
         "  ]\n}\n";
}

}  // namespace qmigrate::sim
