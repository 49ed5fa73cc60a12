// qmigrate inspect DB [TABLE] [--state "f=v,..."] [--json]
// Without TABLE: one line per table. With TABLE: schema, value statistics, coverage, lineage.
// With --state: that state's row, per action q (and lo, hi, sources).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/lineage.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "sources.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct InspectOptions {
  std::string db;
  std::optional<std::string> table;
  std::optional<std::string> state;
  bool json = false;
};

// A table's lineage as the library reads it, or why it cannot be read.
struct LineageView {
  std::optional<Lineage> lineage;
  std::string error;
};

LineageView read_lineage(const std::string& db, const TableInfo& info) {
  try {
    return {parse_lineage(info.lineage_json, db + ": table '" + info.name + "'"), {}};
  } catch (const Error& e) {
    return {std::nullopt, e.what()};
  }
}

// The lineage for --json: the library's shape, other kinds verbatim, null when unreadable.
void add_lineage_json(nlohmann::json& doc, const LineageView& view) {
  doc["lineage"] = view.lineage ? nlohmann::json::parse(view.lineage->to_json()) : nullptr;
  if (!view.error.empty()) doc["lineage_error"] = view.error;
}

std::string text_of(const nlohmann::json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

// The object of a lineage kind this tool does not type (import, training).
nlohmann::json other_of(const Lineage& lineage) {
  return nlohmann::json::parse(lineage.other_json, nullptr, false);
}

std::string basename_of(const std::string& path) { return fs::path(path).filename().string(); }

// "migrated from old.db:crossroad@1 + b.db:t (intersect)", "imported from q.csv", "-".
std::string lineage_short(const LineageView& view) {
  if (!view.lineage) return "unreadable lineage";
  const Lineage& l = *view.lineage;
  if (l.is_migration()) {
    std::string s = "migrated from ";
    for (size_t i = 0; i < l.sources.size(); ++i)
      s += (i ? " + " : "") + basename_of(l.sources[i].store) + ":" + l.sources[i].table;
    return s + " (" + std::string(to_string(l.options.fuse)) + ")";
  }
  if (l.kind == "import") return "imported from " + basename_of(text_of(other_of(l), "file"));
  return l.kind.empty() ? "-" : l.kind;
}

void print_lineage_detail(const LineageView& view) {
  std::printf("lineage   %s\n", lineage_short(view).c_str());
  if (!view.lineage) {
    std::printf("  error   %s\n", view.error.c_str());
    return;
  }
  const Lineage& l = *view.lineage;
  if (l.is_migration()) {
    for (const auto& s : l.sources) {
      std::printf("  source  %s:%s (%s, hash %s)\n", s.store.c_str(), s.table.c_str(),
                  s.schema.c_str(), s.content_hash.c_str());
      for (const auto& rel : s.relations)
        std::printf("          relation %s\n", rel.file.empty() ? "(text only)" : rel.file.c_str());
    }
    std::printf("  options fuse %s, on-conflict %s, estimate %s, default %s\n",
                std::string(to_string(l.options.fuse)).c_str(),
                std::string(to_string(l.options.on_conflict)).c_str(),
                std::string(to_string(l.options.estimate)).c_str(),
                human(l.options.default_value).c_str());
    std::printf("  by      %s at %s\n", l.tool.c_str(), l.created.c_str());
  } else if (l.kind == "import") {
    const nlohmann::json other = other_of(l);
    std::printf("  file    %s (%s) by %s at %s\n", text_of(other, "file").c_str(),
                text_of(other, "format").c_str(), l.tool.c_str(), l.created.c_str());
  }
}

std::string size_text(const TableInfo& t) {
  return std::to_string(t.states) + " x " + std::to_string(t.actions) + " = " +
         std::to_string(t.states * t.actions) + " pairs";
}

void list_tables(const Store& store, const InspectOptions& opt) {
  const auto tables = store.tables();
  if (opt.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& t : tables) {
      nlohmann::json entry{
          {"name", t.name},       {"schema", t.schema_id},         {"states", t.states},
          {"actions", t.actions}, {"pairs", t.states * t.actions}, {"migrated", t.migrated},
          {"created", t.created}, {"content_hash", t.content_hash}};
      add_lineage_json(entry, read_lineage(opt.db, t));
      list.push_back(std::move(entry));
    }
    print_json({{"db", opt.db}, {"tables", list}});
    return;
  }
  if (tables.empty()) {
    std::printf("%s holds no tables\n", opt.db.c_str());
    return;
  }
  std::vector<std::vector<std::string>> rows{{"NAME", "SCHEMA", "SIZE", "CREATED", "LINEAGE"}};
  for (const auto& t : tables) {
    rows.push_back(
        {t.name, t.schema_id, size_text(t), t.created, lineage_short(read_lineage(opt.db, t))});
  }
  std::vector<size_t> width(5, 0);
  for (const auto& r : rows) {
    for (size_t c = 0; c < r.size(); ++c) width[c] = std::max(width[c], r[c].size());
  }
  for (const auto& r : rows) {
    std::string line;
    for (size_t c = 0; c < r.size(); ++c) {
      line += r[c];
      if (c + 1 < r.size()) line += std::string(width[c] - r[c].size() + 2, ' ');
    }
    std::printf("%s\n", line.c_str());
  }
}

std::string feature_domain(const Feature& f) {
  if (f.type == FeatureType::kInt)
    return "int " + std::to_string(f.min) + ".." + std::to_string(f.max);
  std::string s = "enum ";
  for (size_t i = 0; i < f.values.size(); ++i) s += (i ? ", " : "") + f.values[i];
  return s;
}

// The action part of a pair, "act=C".
std::string format_action(const Schema& schema, uint64_t action) {
  std::vector<uint64_t> digits(schema.action_feature_count());
  schema.decode_action(action, digits);
  std::string s;
  for (size_t i = 0; i < digits.size(); ++i) {
    const Feature& f = schema.features()[schema.state_feature_count() + i];
    s += (i ? "," : "") + f.name + "=" + f.value_text(digits[i]);
  }
  return s;
}

void show_state(const Store& store, const TableInfo& info, const InspectOptions& opt,
                ProgressLine& progress) {
  const Schema schema = with_file(store.path(), [&] { return store.schema(info.name); });
  const auto digits = schema.parse_assignment(*opt.state, false, "--state");
  const uint64_t state = schema.encode_state(digits);
  // Only the chunks that hold the state's pairs are read.
  const uint64_t actions = schema.action_count();
  QTable table{schema, {}, {}, {}, {}};
  ReadOptions read;
  read.pairs = PairRange{state * actions, actions};
  with_file(store.path(), [&] {
    store.for_each_block(info.name, read, [&](const PairBlock& block) {
      table.q.insert(table.q.end(), block.q.begin(), block.q.end());
      table.lo.insert(table.lo.end(), block.lo.begin(), block.lo.end());
      table.hi.insert(table.hi.end(), block.hi.begin(), block.hi.end());
      table.sources.insert(table.sources.end(), block.sources.begin(), block.sources.end());
    });
  });
  (void)progress;  // a few chunks: no progress line
  if (opt.json) {
    nlohmann::json rows = nlohmann::json::array();
    for (uint64_t a = 0; a < actions; ++a) {
      const uint64_t p = a;
      nlohmann::json row{{"action", format_action(schema, a)}, {"q", table.q[p]}};
      if (table.migrated()) {
        row["lo"] = json_number(table.lo[p]);
        row["hi"] = json_number(table.hi[p]);
        row["sources"] = table.sources[p];
      }
      rows.push_back(row);
    }
    print_json({{"db", opt.db},
                {"table", info.name},
                {"schema", schema.id()},
                {"state", schema.format_state(state)},
                {"index", state},
                {"actions", rows}});
    return;
  }
  std::printf("%s in %s: state %s (index %llu)\n", info.name.c_str(), opt.db.c_str(),
              schema.format_state(state).c_str(), static_cast<unsigned long long>(state));
  for (uint64_t a = 0; a < actions; ++a) {
    const uint64_t p = a;
    std::string line = "  " + format_action(schema, a) + "  q " + human(table.q[p]);
    if (table.migrated()) {
      line += "  lo " + human(table.lo[p]) + "  hi " + human(table.hi[p]) + "  sources " +
              std::to_string(table.sources[p]);
    }
    std::printf("%s\n", line.c_str());
  }
}

void show_table(const Store& store, const TableInfo& info, const InspectOptions& opt,
                ProgressLine& progress) {
  // Streamed block by block (bounded memory), in pair order: the sums are those of one pass.
  const Schema schema = with_file(store.path(), [&] { return store.schema(info.name); });
  const uint64_t pairs = schema.pair_count();
  const bool migrated = info.migrated;
  double qmin = std::numeric_limits<double>::infinity(), qmax = -qmin, qsum = 0;
  uint64_t covered = 0;
  double umax = 0, usum = 0;
  std::vector<uint64_t> by_count;  // pairs per number of covering sources
  progress.set_label(opt.db);
  const ProgressFn report = progress.fn();
  with_file(store.path(), [&] {
    store.for_each_block(info.name, ReadOptions{}, [&](const PairBlock& block) {
      for (double v : block.q) {
        qmin = std::min(qmin, v);
        qmax = std::max(qmax, v);
        qsum += v;
      }
      for (uint64_t i = 0; i < block.sources.size(); ++i) {
        const uint32_t n = block.sources[i];
        if (n >= by_count.size()) by_count.resize(n + 1, 0);
        ++by_count[n];
        if (n == 0) continue;
        ++covered;
        const double u = block.hi[i] - block.lo[i];
        usum += u;
        umax = std::max(umax, u);
      }
      if (report)
        report("read",
               static_cast<double>(block.first_pair + block.size) / static_cast<double>(pairs));
    });
  });
  progress.clear();
  const double qmean = pairs ? qsum / static_cast<double>(pairs) : 0;
  const double umean = covered ? usum / static_cast<double>(covered) : 0;
  const LineageView lineage = read_lineage(opt.db, info);

  if (opt.json) {
    nlohmann::json doc{
        {"db", opt.db},
        {"table", info.name},
        {"schema", nlohmann::json::parse(schema.to_json())},
        {"states", schema.state_count()},
        {"actions", schema.action_count()},
        {"pairs", pairs},
        {"migrated", migrated},
        {"created", info.created},
        {"content_hash", info.content_hash},
        {"q",
         {{"min", json_number(qmin)}, {"max", json_number(qmax)}, {"mean", json_number(qmean)}}}};
    add_lineage_json(doc, lineage);
    if (migrated) {
      doc["coverage"] = {{"covered", covered},
                         {"pairs", pairs},
                         {"uncertainty_mean", umean},
                         {"uncertainty_max", umax},
                         {"pairs_by_source_count", by_count}};
    }
    print_json(doc);
    return;
  }
  std::printf("table     %s in %s\n", info.name.c_str(), opt.db.c_str());
  std::printf("schema    %s: %llu states x %llu actions = %llu pairs\n", schema.id().c_str(),
              static_cast<unsigned long long>(schema.state_count()),
              static_cast<unsigned long long>(schema.action_count()),
              static_cast<unsigned long long>(pairs));
  for (const auto& f : schema.features()) {
    std::printf("  %-6s  %s  %s\n", f.is_state ? "state" : "action", f.name.c_str(),
                feature_domain(f).c_str());
  }
  std::printf("q         min %s  max %s  mean %s\n", human(qmin).c_str(), human(qmax).c_str(),
              human(qmean).c_str());
  if (migrated) {
    std::printf("coverage  %llu of %llu pairs (%s) covered; uncertainty mean %s max %s\n",
                static_cast<unsigned long long>(covered), static_cast<unsigned long long>(pairs),
                percent(covered, pairs).c_str(), human(umean).c_str(), human(umax).c_str());
    std::string by;
    for (size_t n = 0; n < by_count.size(); ++n) {
      if (by_count[n])
        by += (by.empty() ? "" : ", ") + std::to_string(by_count[n]) + " by " + std::to_string(n);
    }
    std::printf("sources   %s\n", by.c_str());
  }
  std::printf("created   %s\n", info.created.c_str());
  std::printf("hash      %s\n", info.content_hash.c_str());
  print_lineage_detail(lineage);
}

void run_inspect(const InspectOptions& opt) {
  ProgressLine progress(!opt.json);
  const fs::path db(opt.db);
  const Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
  if (!opt.table && !opt.state) {
    with_file(db, [&] { list_tables(store, opt); });
    return;
  }
  const TableInfo info = with_file(db, [&] { return choose_table(store, opt.table); });
  if (opt.state) {
    show_state(store, info, opt, progress);
  } else {
    show_table(store, info, opt, progress);
  }
}

}  // namespace

void setup_inspect(CLI::App& app) {
  auto opt = std::make_shared<InspectOptions>();
  CLI::App* sub = app.add_subcommand(
      "inspect", "Show the tables of a store, one table in detail, or one state's row");
  sub->add_option("DB", opt->db, "The store")->required();
  sub->add_option("TABLE", opt->table,
                  "Show this table: schema, value statistics, coverage and lineage");
  sub->add_option(
         "--state", opt->state,
         "Show this state's q per action (and lo, hi, sources), every state feature by name")
      ->type_name("\"F=V,...\"");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Examples:\n"
      "  qmigrate inspect old.db\n"
      "  qmigrate inspect old.db crossroad@2\n"
      "  qmigrate inspect old.db crossroad@2 --state \"occ_v=3,occ_h=0,green=V\"");
  sub->callback([opt] { run_inspect(*opt); });
}

}  // namespace qmigrate::cli
