// qmigrate relation init OLD-SCHEMA.json NEW-SCHEMA.json [-o R.json] [--replace]: a scaffold
// relation, valid as written ("same" where an old feature's name and domain equal a new one's,
// placeholders "any" elsewhere).
#include <memory>
#include <optional>
#include <string>

#include "cli_errors.h"
#include "qmigrate/relation_check.h"
#include "relation_common.h"

namespace qmigrate::cli {

namespace {

struct RelationInitOptions {
  std::string old_schema;
  std::string new_schema;
  std::optional<std::string> output;
  bool replace = false;
};

void run_relation_init(const RelationInitOptions& opt) {
  const Schema from = Schema::load_file(opt.old_schema);
  const Schema to = Schema::load_file(opt.new_schema);
  write_relation(relation_scaffold(from, to), opt.output, opt.replace);
}

}  // namespace

void setup_relation_init(CLI::App& relation) {
  auto opt = std::make_shared<RelationInitOptions>();
  CLI::App* sub = relation.add_subcommand("init", "Write a scaffold relation between two schemas");
  sub->add_option("OLD-SCHEMA", opt->old_schema, "The source schema (JSON)")->required();
  sub->add_option("NEW-SCHEMA", opt->new_schema, "The target schema (JSON)")->required();
  sub->add_option("-o", opt->output, "Write the relation here (default: stdout)");
  sub->add_flag("--replace", opt->replace, "Overwrite an existing -o file");
  sub->footer(
      "Example:\n  qmigrate relation init schemas/crossroad-1.json schemas/crossroad-2.json -o "
      "r.json");
  sub->callback([opt] { run_relation_init(*opt); });
}

}  // namespace qmigrate::cli
