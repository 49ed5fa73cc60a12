// qmigrate explain NEW-SCHEMA.json --from OLD.db[:TABLE] [--relation R.json] --pair "f=v,..."
// For one target pair: each source's image with its Q-values and interval, the fused interval
// and the estimate.
#include <cstdio>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/migration.h"
#include "qmigrate/schema.h"
#include "sources.h"
#include "transfer_flags.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

constexpr size_t kMaxImageLines = 20;  // human output; --json lists the whole image

struct ExplainOptions {
  std::string new_schema;
  SourceFlags source_flags;
  std::string pair;
  TransferFlags transfer;
  bool json = false;
};

std::string interval(double lo, double hi) { return "[" + human(lo) + ", " + human(hi) + "]"; }

// The rows of a `table` rule that a step's new pairs match (docs/reference.md, "explain").
struct MatchedRows {
  std::string relation;  // the step's file
  size_t rule = 0;
  std::string label;
  std::vector<std::string> rows;  // "occ_v=3 -> dist_v=2", in file order
  bool otherwise_any = false;     // what a new combination without rows relates to
};

// For every step of the source's chain, the rows of its table rules matched by the pairs the
// target pair reaches at the step's `to` schema: the target pair itself for the last step, the
// listed intermediate pairs for the others.
std::vector<MatchedRows> matched_rows(const ResolvedSource& s, const Schema& target, uint64_t pair,
                                      const std::vector<IntermediatePairs>& intermediate) {
  std::vector<MatchedRows> out;
  const size_t n = s.relations.size();
  for (size_t k = 0; k < n; ++k) {
    const Relation& rel = s.relations[k];
    const Schema& to = k + 1 == n ? target : s.via[k];
    const std::vector<uint64_t> last{pair};
    const std::vector<uint64_t>& pairs = k + 1 == n ? last : intermediate[k].pairs;
    std::vector<uint64_t> digits(to.features().size());
    for (size_t r = 0; r < rel.rule_count(); ++r) {
      if (rel.rule_kind(r) != Relation::RuleKind::kTable) continue;
      std::set<size_t> rows;
      for (uint64_t p : pairs) {
        to.decode_pair(p, digits);
        for (size_t row : rel.table_rows_matching(r, digits)) rows.insert(row);
      }
      MatchedRows m{
          s.relation_files[k].string(), r, rel.rule_label(r), {}, rel.table_otherwise_any(r)};
      for (size_t row : rows) m.rows.push_back(rel.table_row_text(r, row));
      out.push_back(std::move(m));
    }
  }
  return out;
}

void run_explain(const ExplainOptions& opt, std::vector<MigrationSource> sources_given) {
  ProgressLine progress(!opt.json);
  const fs::path schema_path(opt.new_schema);
  MigrationRequest request;
  request.target = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  request.sources = std::move(sources_given);
  request.options = opt.transfer.options();
  request.via = opt.source_flags.via_paths();
  const Schema& target = request.target;
  const auto digits = target.parse_assignment(opt.pair, true, "--pair");
  const uint64_t pair = target.encode_pair(digits);
  const PairReport report = explain_pair(request, pair, migration_progress(progress));
  progress.clear();
  const PairExplanation& e = report.explanation;
  const auto& sources = report.sources;
  const auto relation_text = [](const ResolvedSource& s) {
    std::string text;
    for (const auto& file : s.relation_files)
      text += (text.empty() ? "" : " then ") + file.string();
    return text;
  };

  if (opt.json) {
    nlohmann::json list = nlohmann::json::array();
    for (size_t i = 0; i < sources.size(); ++i) {
      const auto& se = e.sources[i];
      const Schema& old = sources[i].schema;
      nlohmann::json image = nlohmann::json::array();
      for (size_t k = 0; k < se.image.size(); ++k) {
        image.push_back(
            {{"pair", old.format_pair(se.image[k])}, {"index", se.image[k]}, {"q", se.values[k]}});
      }
      nlohmann::json via = nlohmann::json::array();
      for (const IntermediatePairs& level : report.intermediate[i]) {
        const Schema& mid = sources[i].via[via.size()];
        nlohmann::json pairs = nlohmann::json::array();
        for (uint64_t p : level.pairs)
          pairs.push_back({{"pair", mid.format_pair(p)}, {"index", p}});
        via.push_back(
            {{"schema", level.schema},
             {"count", level.count > kMaxListedIntermediatePairs ? nlohmann::json(nullptr)
                                                                 : nlohmann::json(level.count)},
             {"pairs", pairs}});
      }
      nlohmann::json tables = nlohmann::json::array();
      for (const auto& m : matched_rows(sources[i], target, pair, report.intermediate[i]))
        tables.push_back({{"relation", m.relation},
                          {"rule", m.label},
                          {"rows", m.rows},
                          {"otherwise", m.otherwise_any ? "any" : "none"}});
      list.push_back({{"db", sources[i].store.string()},
                      {"table", sources[i].table.name},
                      {"relation", relation_text(sources[i])},
                      {"intermediate", via},
                      {"table_rows", tables},
                      {"covers", se.covers},
                      {"lo", se.covers ? json_number(se.lo) : nlohmann::json(nullptr)},
                      {"hi", se.covers ? json_number(se.hi) : nlohmann::json(nullptr)},
                      {"image", image}});
    }
    print_json({{"pair", target.format_pair(pair)},
                {"index", pair},
                {"schema", target.id()},
                {"sources", list},
                {"covering", e.covering},
                {"conflict", e.conflict},
                {"lo", json_number(e.lo)},
                {"hi", json_number(e.hi)},
                {"q", json_number(e.q)},
                {"options", options_json(request.options)}});
    return;
  }

  std::printf("pair %s of %s (index %llu)\n", target.format_pair(pair).c_str(), target.id().c_str(),
              static_cast<unsigned long long>(pair));
  for (size_t i = 0; i < sources.size(); ++i) {
    const auto& se = e.sources[i];
    const Schema& old = sources[i].schema;
    std::printf("source %zu, %s (relation %s): ", i + 1, sources[i].label().c_str(),
                relation_text(sources[i]).c_str());
    std::string details;
    for (size_t k = 0; k < report.intermediate[i].size(); ++k) {
      const IntermediatePairs& level = report.intermediate[i][k];
      const Schema& mid = sources[i].via[k];
      if (level.count > kMaxListedIntermediatePairs) {
        details += "  via " + level.schema + ": more than " +
                   std::to_string(kMaxListedIntermediatePairs) + " intermediate pairs\n";
        continue;
      }
      details += "  via " + level.schema + ": " + std::to_string(level.count) +
                 " intermediate pair" + (level.count == 1 ? "" : "s") + "\n";
      for (size_t k2 = 0; k2 < level.pairs.size() && k2 < kMaxImageLines; ++k2)
        details += "    " + mid.format_pair(level.pairs[k2]) + "\n";
      if (level.pairs.size() > kMaxImageLines)
        details += "    ... " + std::to_string(level.pairs.size() - kMaxImageLines) + " more\n";
    }
    for (const auto& m : matched_rows(sources[i], target, pair, report.intermediate[i])) {
      details +=
          "  " + m.relation + " " + m.label + ": " + std::to_string(m.rows.size()) +
          " matching table row" + (m.rows.size() == 1 ? "" : "s") +
          (m.rows.empty() ? std::string(m.otherwise_any ? ", otherwise any" : ", otherwise none")
                          : std::string()) +
          "\n";
      for (size_t r = 0; r < m.rows.size() && r < kMaxImageLines; ++r)
        details += "    " + m.rows[r] + "\n";
      if (m.rows.size() > kMaxImageLines)
        details += "    ... " + std::to_string(m.rows.size() - kMaxImageLines) + " more\n";
    }
    if (!se.covers) {
      std::printf("no old pair, not covered\n%s", details.c_str());
      continue;
    }
    std::printf("%zu old pair%s\n%s", se.image.size(), se.image.size() == 1 ? "" : "s",
                details.c_str());
    for (size_t k = 0; k < se.image.size() && k < kMaxImageLines; ++k) {
      std::printf("  %s  q %s\n", old.format_pair(se.image[k]).c_str(),
                  human(se.values[k]).c_str());
    }
    if (se.image.size() > kMaxImageLines)
      std::printf("  ... %zu more\n", se.image.size() - kMaxImageLines);
    std::printf("  interval %s\n", interval(se.lo, se.hi).c_str());
  }
  if (e.covering == 0) {
    std::printf("not covered by any source: q = %s (--default)\n", human(e.q).c_str());
    return;
  }
  if (e.conflict) {
    std::printf("fused (%s): empty intersection, a conflict; --on-conflict %s gives %s\n",
                opt.transfer.fuse.c_str(), opt.transfer.on_conflict.c_str(),
                interval(e.lo, e.hi).c_str());
  } else {
    std::printf("fused (%s): %s\n", opt.transfer.fuse.c_str(), interval(e.lo, e.hi).c_str());
  }
  std::printf("estimate (%s): q = %s\n", opt.transfer.estimate.c_str(), human(e.q).c_str());
}

}  // namespace

void setup_explain(CLI::App& app) {
  auto opt = std::make_shared<ExplainOptions>();
  CLI::App* sub = app.add_subcommand("explain",
                                     "Show how one pair of the new schema gets its value: each "
                                     "source's image, intervals, fusion, estimate");
  sub->add_option("NEW-SCHEMA.json", opt->new_schema, "The schema of the new controller")
      ->required();
  add_source_flags(*sub, opt->source_flags, true);
  sub->add_option("--pair", opt->pair, "The target pair, every state and action feature by name")
      ->required()
      ->type_name("\"F=V,...\"");
  add_transfer_flags(*sub, opt->transfer);
  sub->add_flag("--json", opt->json,
                "Print the report as one JSON document (with the whole image)");
  sub->footer(
      "Example:\n"
      "  qmigrate explain schemas/crossroad-2.json --from old.db --pair "
      "\"occ_v=3,occ_h=0,green=V,act=C\"");
  sub->callback([opt, sub] { run_explain(*opt, opt->source_flags.pair(*sub, true)); });
}

}  // namespace qmigrate::cli
