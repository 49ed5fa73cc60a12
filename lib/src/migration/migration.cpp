// migrate(), dry_run() and explain_pair(): one request, resolved and read the same way, then
// transferred and (for migrate) written with its lineage in one store transaction.
#include "qmigrate/migration.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <system_error>
#include <utility>

#include "migration/chain.h"
#include "migration/discovery.h"
#include "qmigrate/error.h"
#include "qmigrate/version.h"
#include "transfer/transfer_stream.h"

namespace qmigrate {

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

bool same_file(const fs::path& a, const fs::path& b) {
  std::error_code ec;
  const bool eq = fs::equivalent(a, b, ec);
  return !ec && eq;
}

void validate(const MigrationRequest& request) {
  if (request.sources.empty())
    throw Error(Error::Kind::kInvalid, "a migration needs at least one source table");
  for (size_t i = 0; i < request.sources.size(); ++i) {
    const MigrationSource& s = request.sources[i];
    const std::string which = "source " + std::to_string(i + 1);
    if (s.store.empty()) throw Error(Error::Kind::kInvalid, which + " names no store");
  }
  if (!std::isfinite(request.options.default_value))
    throw Error(Error::Kind::kInvalid,
                "the default value for uncovered pairs must be a finite number");
  if (request.options.threads < 0)
    throw Error(Error::Kind::kInvalid, "the thread count must be 0 (all cores) or positive, not " +
                                           std::to_string(request.options.threads));
}

void tell(const MigrationProgress& progress, std::string_view subject) {
  if (progress.subject) progress.subject(subject);
}

TransferOptions with_progress(const MigrationRequest& request, const MigrationProgress& progress) {
  TransferOptions options = request.options;
  if (progress.progress) options.progress = progress.progress;
  return options;
}

// The sources of a request, resolved (tables, schemas, relations) and, when asked, read.
struct Inputs {
  std::vector<ResolvedSource> sources;
  std::vector<QTable> tables;  // per source; empty values until read

  std::vector<TransferSource> transfer_sources() const {
    std::vector<TransferSource> out;
    for (size_t i = 0; i < sources.size(); ++i) out.push_back({&tables[i], &sources[i].relation()});
    return out;
  }
};

ResolvedSource resolve(const Store& store, const MigrationSource& source, const Schema& target,
                       const migration::RelationIndex& index, migration::ViaSchemas& via,
                       int threads) {
  std::optional<fs::path> given;
  if (!source.relations.empty()) given = source.relations.front();
  ResolvedSource r;
  r.store = source.store;
  r.table = with_file(source.store, [&] {
    return migration::choose_source_table(store, source.table, given, target, index);
  });
  r.schema = with_file(source.store, [&] { return store.schema(r.table.name); });
  const std::vector<fs::path> files =
      given ? source.relations : index.discover_chain(r.schema.id(), target.id());
  static_cast<RelationChain&>(r) = migration::load_chain(r.schema, target, files, via, threads);
  return r;
}

// The sources of a request resolved (tables, schemas, relations), their stores open, nothing
// read yet.
struct Resolved {
  std::vector<Store> stores;  // per source
  std::vector<ResolvedSource> sources;
};

// Resolves every source, then lets `check` look at them.
template <class Check>
Resolved resolve_all(const MigrationRequest& request, const MigrationProgress& progress,
                     Check&& check) {
  const migration::RelationIndex index;
  migration::ViaSchemas via(request.via, request.target);
  Resolved r;
  for (const MigrationSource& source : request.sources) {
    tell(progress, source.store.string());
    r.stores.push_back(with_file(
        source.store, [&] { return Store::open(source.store, Store::Access::kReadOnly); }));
    r.sources.push_back(
        resolve(r.stores.back(), source, request.target, index, via, request.options.threads));
  }
  via.check_all_used();
  check(r.sources);
  return r;
}

// Resolves every source, then (if `check` is given) lets it look at them, then reads the
// payloads.
template <class Check>
Inputs load(const MigrationRequest& request, const MigrationProgress& progress, Check&& check) {
  Resolved r = resolve_all(request, progress, check);
  Inputs in;
  for (size_t i = 0; i < r.sources.size(); ++i) {
    const ResolvedSource& s = r.sources[i];
    tell(progress, s.label());
    in.tables.push_back(
        with_file(s.store, [&] { return r.stores[i].read(s.table.name, progress.progress); }));
  }
  in.sources = std::move(r.sources);
  return in;
}

// Runs `fn`; with one source of one relation, its errors name the relation file (a composed
// relation names its files in its origin).
template <class Fn>
auto named_by_relation(const std::vector<ResolvedSource>& sources, Fn&& fn) {
  if (sources.size() == 1 && sources.front().relation_files.size() == 1)
    return with_file(sources.front().relation_files.front(), fn);
  return fn();
}

// Runs the engine (see named_by_relation).
template <class Fn>
auto compute(const Inputs& in, Fn&& fn) {
  const auto sources = in.transfer_sources();
  return named_by_relation(in.sources, [&] { return fn(sources); });
}

// Validates the request; the report names the output store and table (the defaults applied).
MigrationReport validated_report(const MigrationRequest& request) {
  validate(request);
  MigrationReport report;
  report.store =
      request.output.store.empty() ? request.sources.front().store : request.output.store;
  report.table = request.output.table.empty() ? request.target.id() : request.output.table;
  return report;
}

// Refuses an existing output name (without replace) and replacing a source table before any
// payload is read; the output store is only looked at here.
void check_output(const fs::path& db, const std::string& name, bool replace,
                  const std::vector<ResolvedSource>& sources) {
  for (const auto& s : sources) {
    if (s.table.name == name && same_file(s.store, db)) {
      throw Error(Error::Kind::kExists,
                  "the new table '" + name + "' would replace its source table in " + db.string() +
                      "; choose another name with --name or another DB with -o");
    }
  }
  std::error_code ec;
  if (!fs::exists(db, ec)) return;
  const Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
  if (!replace && store.find(name)) {
    throw Error(Error::Kind::kExists,
                "a table '" + name + "' exists already in " + db.string() +
                    "; use --replace to overwrite it or --name to choose another name");
  }
}

Lineage lineage_of(const MigrationRequest& request, const std::vector<ResolvedSource>& sources,
                   const TransferStats& stats) {
  Lineage l;
  l.kind = "migration";
  l.target_schema = request.target.id();
  for (const auto& s : sources) {
    LineageSource ls{lineage_path(s.store), s.table.name, s.table.schema_id,
                     s.table.content_hash,  {},           {}};
    for (size_t k = 0; k < s.relations.size(); ++k) {
      const Relation& rel = s.relations[k];
      ls.relations.push_back(
          {lineage_path(s.relation_files[k]), rel.text(), rel.from_id(), rel.to_id()});
    }
    for (size_t k = 0; k < s.via.size(); ++k) {
      ls.via.push_back({s.via[k].id(), s.via_files[k].empty() ? "" : lineage_path(s.via_files[k]),
                        s.via[k].to_json()});
    }
    l.sources.push_back(std::move(ls));
  }
  l.options = LineageOptions::of(request.options);
  l.tool = "qmigrate " + std::string(version());
  l.created = utc_timestamp();
  l.stats = stats;
  return l;
}

// A source that lives in the output store must still be the table that was read, so that the
// lineage's content hash is the one of the values used.
void check_unchanged(const Store& out, const std::vector<ResolvedSource>& sources) {
  for (const auto& s : sources) {
    if (!same_file(s.store, out.path())) continue;
    const auto now = out.find(s.table.name);
    if (!now || now->content_hash != s.table.content_hash) {
      throw Error(Error::Kind::kInvalid, out.path().string() + ": the source table '" +
                                             s.table.name +
                                             "' changed during the migration; run it again");
    }
  }
}

}  // namespace

std::string ResolvedSource::label() const { return store.string() + ":" + table.name; }

MigrationReport migrate(const MigrationRequest& request, const MigrationProgress& progress) {
  const auto start = Clock::now();
  MigrationReport report = validated_report(request);
  Inputs in = load(request, progress, [&](const std::vector<ResolvedSource>& sources) {
    check_output(report.store, report.table, request.output.write.replace, sources);
  });
  report.seconds.load = seconds_since(start);

  const auto compute_start = Clock::now();
  tell(progress, request.target.id());
  TransferOptions options = with_progress(request, progress);
  options.exact_only = true;  // an exact table (or block) is computed as q alone
  // The table is written block by block: computed into the store's buffers by the engine, or
  // (keep_table) copied from the table computed whole first. Either way the same file.
  TableBlocks blocks{request.target, true, {}, {}};
  std::optional<TransferResult> whole;
  std::optional<detail::TransferStream> stream;
  TransferStats streamed_stats;
  double fill_seconds = 0;
  if (request.keep_table) {
    whole = compute(
        in, [&](const auto& sources) { return transfer(request.target, sources, options); });
    blocks.fill = [&](const PairBlockOut& out) -> uint32_t {
      const QTable& t = whole->table;
      const auto copy = [&](const auto& from, auto to) {
        std::copy_n(from.begin() + static_cast<std::ptrdiff_t>(out.first_pair), out.size,
                    to.begin());
      };
      copy(t.q, out.q);
      if (t.compact()) return t.exact_sources;
      copy(t.lo, out.lo);
      copy(t.hi, out.hi);
      copy(t.sources, out.sources);
      return 0;
    };
  } else {
    compute(in, [&](const auto& sources) {
      stream.emplace(request.target, sources, options);
      return 0;
    });
    blocks.fill = [&](const PairBlockOut& out) {
      const auto fill_start = Clock::now();
      const uint32_t exact = named_by_relation(in.sources, [&] {
        return stream->fill(out.first_pair, out.q, out.lo, out.hi, out.sources);
      });
      if (out.first_pair + out.size == request.target.pair_count()) {
        // The last block: the rest of the write (packing, storing) needs neither the engine
        // nor the sources' values, so it holds its buffers alone (the peak of a table of few
        // blocks).
        streamed_stats = stream->stats();
        stream.reset();
        std::vector<QTable>().swap(in.tables);
      }
      fill_seconds += seconds_since(fill_start);
      return exact;
    };
  }
  const auto stats = [&] { return whole ? whole->stats : streamed_stats; };
  blocks.final_lineage = [&] {
    report.lineage = lineage_of(request, in.sources, stats());
    return report.lineage.to_json();
  };
  report.seconds.compute = seconds_since(compute_start);

  const auto store_start = Clock::now();
  tell(progress, report.store.string());
  // The lineage the blocks are checked against: the final one has the statistics too.
  const std::string lineage_json = lineage_of(request, in.sources, {}).to_json();
  with_file(report.store, [&] {
    Store out = Store::open(report.store, Store::Access::kReadWrite);
    Store::Transaction transaction(out);
    check_unchanged(out, in.sources);
    out.write(report.table, blocks, lineage_json, request.output.write, progress.progress);
    report.written = out.find(report.table);
    transaction.commit();
  });
  // The engine's time inside the write counts as compute, the rest as store.
  report.seconds.compute += fill_seconds;
  report.seconds.store = seconds_since(store_start) - fill_seconds;
  report.seconds.total = seconds_since(start);
  report.sources = std::move(in.sources);
  report.stats = stats();
  if (whole) {
    report.table_data = std::move(whole->table);
  } else {
    report.table_data.schema = request.target;
  }
  return report;
}

MigrationReport dry_run(const MigrationRequest& request, const MigrationProgress& progress) {
  const auto start = Clock::now();
  MigrationReport report = validated_report(request);
  Inputs in = load(request, progress, [](const auto&) {});
  report.seconds.load = seconds_since(start);

  const auto compute_start = Clock::now();
  tell(progress, request.target.id());
  const TransferOptions options = with_progress(request, progress);
  report.stats = compute(
      in, [&](const auto& sources) { return transfer_stats(request.target, sources, options); });
  report.seconds.compute = seconds_since(compute_start);
  report.seconds.total = seconds_since(start);
  report.lineage = lineage_of(request, in.sources, report.stats);
  report.table_data.schema = request.target;
  report.sources = std::move(in.sources);
  return report;
}

PairReport explain_pair(const MigrationRequest& request, uint64_t pair,
                        const MigrationProgress& progress) {
  validate(request);
  Resolved in = resolve_all(request, progress, [](const auto&) {});
  // Each source's values are read at its image only (Store::read_pairs). A store's error
  // passes the relation's naming unchanged: it names its own file.
  struct StoreFailure {
    Error error;
  };
  std::vector<ExplainSource> sources;
  for (size_t i = 0; i < in.sources.size(); ++i) {
    const ResolvedSource& s = in.sources[i];
    const Store& store = in.stores[i];
    sources.push_back(
        {&s.schema, &s.relation(), [&s, &store](std::span<const uint64_t> pairs) {
           try {
             return with_file(s.store, [&] {
               return store
                   .read_pairs(
                       s.table.name, pairs,
                       ReadOptions{
                           .q = true, .lo = false, .hi = false, .sources = false, .pairs = {}})
                   .q;
             });
           } catch (const Error& error) {
             throw StoreFailure{error};
           }
         }});
  }
  PairReport report;
  try {
    report.explanation = named_by_relation(
        in.sources, [&] { return explain(request.target, sources, pair, request.options); });
  } catch (const StoreFailure& failure) {
    throw failure.error;
  }
  for (const ResolvedSource& s : in.sources) {
    report.intermediate.push_back(
        migration::intermediate_pairs(s, request.target, pair, request.options.threads));
  }
  report.sources = std::move(in.sources);
  return report;
}

}  // namespace qmigrate
