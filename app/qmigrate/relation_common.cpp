// qmigrate relation init|test|fit (see relation_common.h).
#include "relation_common.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <system_error>

#include "cli_errors.h"
#include "commands.h"
#include "qmigrate/error.h"
#include "qmigrate/install_dirs.h"
#include "qmigrate/schema_search.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

Schema schema_by_identity(const std::string& id, const std::optional<std::string>& explicit_path) {
  if (explicit_path) {
    Schema schema = Schema::load_file(*explicit_path);
    if (schema.id() != id) {
      throw Error(Error::Kind::kInvalid, *explicit_path + ": the schema is " + schema.id() +
                                             " but the relation names " + id);
    }
    return schema;
  }
  // The installed share directory holds migrations/ and schemas/ side by side.
  const fs::path share = installed_share_dir();
  const fs::path share_schemas = share.empty() ? fs::path() : share / "schemas";
  return find_schema(id, default_schema_search(share_schemas));
}

void write_relation(const std::string& text, const std::optional<std::string>& output,
                    bool replace) {
  if (!output) {
    if (std::fwrite(text.data(), 1, text.size(), stdout) != text.size() || std::fflush(stdout)) {
      throw Error(Error::Kind::kIo, "stdout: cannot write the relation");
    }
    return;
  }
  const fs::path path(*output);
  std::error_code ec;
  if (fs::exists(path, ec) && !replace) {
    throw Error(Error::Kind::kExists, *output + ": exists already (use --replace to overwrite it)");
  }
  if (fs::exists(path, ec) && !fs::is_regular_file(path, ec)) {
    throw Error(Error::Kind::kInvalid, *output + ": not a regular file");
  }
  const fs::path temp = path.string() + ".tmp-qmigrate";
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    out << text;
    out.flush();
    if (!out) {
      fs::remove(temp, ec);
      throw Error(Error::Kind::kIo, *output + ": cannot write the relation");
    }
  }
  fs::rename(temp, path, ec);
  if (ec) {
    fs::remove(temp, ec);
    throw Error(Error::Kind::kIo, *output + ": cannot write the relation (" + ec.message() + ")");
  }
}

void setup_relation(CLI::App& app) {
  CLI::App* sub = app.add_subcommand(
      "relation",
      "Write, test and learn relations: init a scaffold, test it against a paired "
      "log, fit unknown rules from one");
  sub->require_subcommand(1);
  setup_relation_init(*sub);
  setup_relation_test(*sub);
  setup_relation_fit(*sub);
}

}  // namespace qmigrate::cli
