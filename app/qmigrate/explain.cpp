// qmigrate explain NEW-SCHEMA.json --from OLD.db[:TABLE] [--relation R.json] --pair "f=v,..."
// For one target pair: each source's image with its Q-values and interval, the fused interval
// and the estimate.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/schema.h"
#include "qmigrate/transfer.h"
#include "sources.h"
#include "transfer_flags.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

constexpr size_t kMaxImageLines = 20;  // human output; --json lists the whole image

struct ExplainOptions {
  std::string new_schema;
  SourceFlags source_flags;
  std::vector<SourceSpec> sources;
  std::string pair;
  TransferFlags transfer;
  bool json = false;
};

std::string interval(double lo, double hi) { return "[" + human(lo) + ", " + human(hi) + "]"; }

void run_explain(const ExplainOptions& opt) {
  ProgressLine progress(!opt.json);
  const fs::path schema_path(opt.new_schema);
  const Schema target = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  const auto digits = target.parse_assignment(opt.pair, true, "--pair");
  const uint64_t pair = target.encode_pair(digits);

  std::vector<LoadedSource> sources;
  for (const auto& spec : opt.sources) {
    progress.set_label(spec.db.string());
    sources.push_back(load_source(spec, target, true, progress.fn()));
  }
  progress.clear();
  const TransferOptions options = opt.transfer.options();
  const auto inputs = transfer_sources(sources);
  const PairExplanation e = sources.size() == 1
                                ? with_file(sources.front().resolved.relation_path,
                                            [&] { return explain(target, inputs, pair, options); })
                                : explain(target, inputs, pair, options);

  if (opt.json) {
    nlohmann::json list = nlohmann::json::array();
    for (size_t i = 0; i < sources.size(); ++i) {
      const auto& se = e.sources[i];
      const Schema& old = sources[i].resolved.schema;
      nlohmann::json image = nlohmann::json::array();
      for (size_t k = 0; k < se.image.size(); ++k) {
        image.push_back(
            {{"pair", old.format_pair(se.image[k])}, {"index", se.image[k]}, {"q", se.values[k]}});
      }
      list.push_back({{"db", sources[i].spec.db.string()},
                      {"table", sources[i].resolved.info.name},
                      {"relation", sources[i].resolved.relation_path.string()},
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
                {"options", opt.transfer.to_json()}});
    return;
  }

  std::printf("pair %s of %s (index %llu)\n", target.format_pair(pair).c_str(), target.id().c_str(),
              static_cast<unsigned long long>(pair));
  for (size_t i = 0; i < sources.size(); ++i) {
    const auto& se = e.sources[i];
    const Schema& old = sources[i].resolved.schema;
    std::printf("source %zu, %s (relation %s): ", i + 1, source_label(sources[i]).c_str(),
                sources[i].resolved.relation_path.string().c_str());
    if (!se.covers) {
      std::printf("no old pair, not covered\n");
      continue;
    }
    std::printf("%zu old pair%s\n", se.image.size(), se.image.size() == 1 ? "" : "s");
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
  sub->callback([opt, sub] {
    opt->sources = opt->source_flags.pair(*sub, true);
    run_explain(*opt);
  });
}

}  // namespace qmigrate::cli
