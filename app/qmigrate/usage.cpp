#include "usage.h"

#include <cstdio>
#include <string>

namespace qmigrate::cli {

namespace {

struct Synopsis {
  const char* command;
  const char* text;
};

constexpr Synopsis kSynopses[] = {
    {"migrate",
     "qmigrate OLD.db NEW-SCHEMA.json [--relation R.json] [-o OUT.db] [options]\n"
     "       qmigrate migrate NEW-SCHEMA.json --from A.db[:TABLE] [--relation RA.json]...\n"
     "                        [--from B.db[:TABLE] [--relation RB.json]...]... [-o OUT.db] "
     "[options]\n"
     "         options: --name NAME  --fuse intersect|hull  --on-conflict narrowest|hull  --via "
     "S.json\n"
     "                  --estimate midrange|min|max|mean|median  --default VALUE  --replace  "
     "--json"},
    {"check",
     "qmigrate check NEW-SCHEMA.json [--from OLD.db[:TABLE] | --old-schema OLD.json]\n"
     "                      [--relation R.json]... [--via S.json]... [--json]"},
    {"explain",
     "qmigrate explain NEW-SCHEMA.json --from OLD.db[:TABLE] [--relation R.json]... [--via "
     "S.json]...\n"
     "                        --pair \"F=V,...\" [--json]"},
    {"import",
     "qmigrate import DB --schema S.json (--csv FILE | --npy FILE) [--name NAME] [--replace]"},
    {"export",
     "qmigrate export DB [TABLE] (--csv FILE | --npy FILE [--field q|lo|hi|sources]) [--force]"},
    {"inspect", "qmigrate inspect DB [TABLE] [--state \"F=V,...\"] [--json]"},
    {"verify", "qmigrate verify DB [TABLE] [--json]"},
    {"rm", "qmigrate rm DB TABLE... [--force] [--json]"},
    {"relation",
     "qmigrate relation init OLD-SCHEMA.json NEW-SCHEMA.json [-o R.json] [--replace]\n"
     "       qmigrate relation test R.json --log LOG.csv [--old-schema O.json] [--new-schema "
     "N.json]\n"
     "                              [--max-violations FRACTION] [--json]\n"
     "       qmigrate relation fit OLD-SCHEMA.json NEW-SCHEMA.json --log LOG.csv [--base R.json]\n"
     "                             [--fit OLDFEATS:NEWFEATS]... [--min-count N] [--holdout "
     "FRACTION]\n"
     "                             [-o R.json] [--replace] [--json]"},
};

}  // namespace

void print_usage(std::string_view command) {
  std::string text;
  for (const auto& s : kSynopses) {
    if (command == s.command) text = std::string("usage: ") + s.text + "\n";
  }
  if (text.empty()) {
    text = "usage:";
    for (const auto& s : kSynopses)
      text += std::string(text == "usage:" ? " " : "       ") + s.text + "\n";
    text += "Run 'qmigrate --help' for more, or 'qmigrate COMMAND --help' for one command.\n";
  } else {
    text += "Run 'qmigrate " + std::string(command) + " --help' for more.\n";
  }
  std::fputs(text.c_str(), stderr);
}

}  // namespace qmigrate::cli
