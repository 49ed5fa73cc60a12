// qmigrate export DB [TABLE] (--csv FILE | --npy FILE [--field q|lo|hi|sources]) [--force]
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "cli_errors.h"
#include "commands.h"
#include "progress_line.h"
#include "qmigrate/io.h"
#include "qmigrate/store.h"
#include "sources.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct ExportOptions {
  std::string db;
  std::optional<std::string> table;
  std::string csv;
  std::string npy;
  std::string field = "q";
  bool force = false;
};

// The output must not be the store being read (nor its -wal, -shm or -journal file): the
// export would truncate what it reads. Other SQLite files are refused by write_csv/write_npy
// unless --force.
void check_not_the_store(const fs::path& out, const fs::path& db) {
  for (const char* suffix : {"", "-wal", "-shm", "-journal"}) {
    const fs::path part(db.string() + suffix);
    std::error_code ec;
    if (fs::equivalent(out, part, ec) && !ec)
      throw Error(Error::Kind::kInvalid, "refusing to export into " + out.string() + ": it is " +
                                             (*suffix ? "a file of " : "") + "the store " +
                                             db.string() + " being exported");
  }
}

Field parse_field(const std::string& name) {
  if (name == "lo") return Field::kLo;
  if (name == "hi") return Field::kHi;
  if (name == "sources") return Field::kSources;
  return Field::kQ;
}

void run_export(const ExportOptions& opt) {
  ProgressLine progress(true);
  const fs::path db(opt.db);
  const std::string target = opt.csv.empty() ? opt.npy : opt.csv;
  const bool to_stdout = target == "-";  // then nothing else is printed there
  const fs::path out(to_stdout ? "/dev/stdout" : target);
  if (!to_stdout) check_not_the_store(out, db);
  const Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
  const TableInfo info = with_file(db, [&] { return choose_table(store, opt.table); });
  const bool csv = !opt.csv.empty();
  const Field field = parse_field(opt.field);
  if (field != Field::kQ && !info.migrated) {
    throw Error(Error::Kind::kInvalid, "table '" + info.name + "' in " + db.string() +
                                           " was not migrated, so it has no field '" + opt.field +
                                           "' (only q)");
  }
  progress.set_label(db.string());
  // The table is streamed block by block into the file (bounded memory); npy reads only the
  // field it writes, written as float64 (sources too).
  ReadOptions read;
  if (!csv) {
    read.q = field == Field::kQ;
    read.lo = field == Field::kLo;
    read.hi = field == Field::kHi;
    read.sources = field == Field::kSources;
  }
  const Schema schema = with_file(db, [&] { return store.schema(info.name); });
  const double pairs = static_cast<double>(schema.pair_count());
  const ProgressFn report = progress.fn();
  const OutputOptions output{.overwrite_database = opt.force};
  const auto stream = [&](auto&& write_block) {
    with_file(db, [&] {
      store.for_each_block(info.name, read, [&](const PairBlock& block) {
        with_file(out, [&] { write_block(block); });
        if (report) report("load", static_cast<double>(block.first_pair + block.size) / pairs);
      });
    });
  };
  if (csv) {
    CsvWriter writer =
        with_file(out, [&] { return CsvWriter(out, schema, info.migrated, output); });
    stream([&](const PairBlock& b) { writer.append(b.q, b.lo, b.hi, b.sources); });
    with_file(out, [&] { writer.close(); });
  } else {
    NpyWriter writer = with_file(out, [&] { return NpyWriter(out, schema, output); });
    stream([&](const PairBlock& b) {
      switch (field) {
        case Field::kQ:
          writer.append(b.q);
          break;
        case Field::kLo:
          writer.append(b.lo);
          break;
        case Field::kHi:
          writer.append(b.hi);
          break;
        case Field::kSources:
          writer.append(b.sources);
          break;
      }
    });
    with_file(out, [&] { writer.close(); });
  }
  progress.clear();
  if (!to_stdout) {
    const std::string fields =
        csv ? (info.migrated ? " (q, lo, hi, sources)" : "") : " (" + opt.field + ")";
    std::printf("%s: exported %llu pairs%s to %s\n", info.name.c_str(),
                static_cast<unsigned long long>(schema.pair_count()), fields.c_str(),
                out.string().c_str());
  }
}

}  // namespace

void setup_export(CLI::App& app) {
  auto opt = std::make_shared<ExportOptions>();
  CLI::App* sub = app.add_subcommand("export", "Write a stored table to a CSV or npy file");
  sub->add_option("DB", opt->db, "The store")->required();
  sub->add_option("TABLE", opt->table, "The table (may be left out when the DB holds one table)");
  CLI::Option* csv =
      sub->add_option(
             "--csv", opt->csv,
             "Write a CSV: the features by name, q, and lo, hi, sources for a migrated table "
             "(- for standard output)")
          ->type_name("FILE");
  CLI::Option* npy = sub->add_option("--npy", opt->npy,
                                     "Write one field as a float64 .npy array of shape (|S|, |A|)")
                         ->type_name("FILE");
  csv->excludes(npy);
  sub->add_option("--field", opt->field,
                  "The field for --npy: q, or lo, hi, sources of a migrated table")
      ->check(CLI::IsMember({"q", "lo", "hi", "sources"}))
      ->needs(npy)
      ->default_str("q");
  sub->add_flag("--force", opt->force,
                "Overwrite FILE even when it is an SQLite database (never the store being "
                "exported, which is always refused)");
  sub->footer(
      "Examples:\n"
      "  qmigrate export old.db crossroad@2 --csv new.csv\n"
      "  qmigrate export old.db crossroad@2 --npy lo.npy --field lo");
  sub->callback([opt] {
    if (opt->csv.empty() == opt->npy.empty())
      throw UsageError("export needs one of --csv FILE or --npy FILE");
    run_export(*opt);
  });
}

}  // namespace qmigrate::cli
