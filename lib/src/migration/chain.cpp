// Chains of relations: --via schemas, loading and composing a chain, intermediate pairs.
#include "migration/chain.h"

#include <algorithm>
#include <optional>
#include <string>

#include "migration/discovery.h"
#include "qmigrate/error.h"
#include "qmigrate/install_dirs.h"
#include "relation/compose.h"

namespace qmigrate {

namespace fs = std::filesystem;

SchemaSearch schema_search_path() {
  // The installed share directory holds migrations/ and schemas/ side by side.
  const fs::path share = installed_share_dir();
  return default_schema_search(share.empty() ? fs::path() : share / "schemas");
}

RelationChain load_chain(const Schema& from, const Schema& to,
                         const std::vector<fs::path>& relation_files,
                         const std::vector<fs::path>& via, int threads) {
  migration::ViaSchemas schemas(via, to);
  const std::vector<fs::path> files =
      relation_files.empty() ? migration::RelationIndex().discover_chain(from.id(), to.id())
                             : relation_files;
  RelationChain chain = migration::load_chain(from, to, files, schemas, threads);
  schemas.check_all_used();
  return chain;
}

std::vector<fs::path> discover_chain(std::string_view from_id, std::string_view to_id) {
  return migration::RelationIndex().discover_chain(from_id, to_id);
}

namespace migration {

namespace {

std::string search_text(const SchemaSearch& search) {
  std::string s;
  for (const auto& dir : search.directories) s += (s.empty() ? "" : ", ") + dir.string();
  return s.empty() ? std::string("no directory") : s;
}

}  // namespace

ViaSchemas::ViaSchemas(const std::vector<fs::path>& files, const Schema& target) {
  for (const fs::path& file : files) {
    Schema schema = with_file(file, [&] { return Schema::load_file(file); });
    for (const auto& [other_file, other] : schemas_) {
      if (other.id() == schema.id()) {
        throw Error(Error::Kind::kInvalid,
                    "--via " + file.string() + " and --via " + other_file.string() +
                        " are both schema " + schema.id() + "; give each intermediate schema once");
      }
    }
    if (schema.id() == target.id() && schema.to_json() != target.to_json()) {
      throw Error(Error::Kind::kInvalid, file.string() + ": --via gives schema " + schema.id() +
                                             ", which conflicts with the new schema of that "
                                             "identity (their features differ)");
    }
    schemas_.emplace_back(file, std::move(schema));
  }
  used_.assign(schemas_.size(), false);
}

const std::pair<fs::path, Schema>* ViaSchemas::take(std::string_view id) {
  for (size_t i = 0; i < schemas_.size(); ++i) {
    if (schemas_[i].second.id() == id) {
      used_[i] = true;
      return &schemas_[i];
    }
  }
  return nullptr;
}

void ViaSchemas::check_end(const Schema& source, std::string_view where) const {
  for (const auto& [file, schema] : schemas_) {
    if (schema.id() == source.id() && schema.to_json() != source.to_json()) {
      throw Error(Error::Kind::kInvalid, file.string() + ": --via gives schema " + schema.id() +
                                             ", which conflicts with the schema of " +
                                             std::string(where) + " (their features differ)");
    }
  }
}

void ViaSchemas::check_all_used() const {
  for (size_t i = 0; i < schemas_.size(); ++i) {
    if (!used_[i]) {
      throw Error(Error::Kind::kInvalid, schemas_[i].first.string() + ": --via gives schema " +
                                             schemas_[i].second.id() +
                                             ", which no step of the chain goes through");
    }
  }
}

RelationChain load_chain(const Schema& from, const Schema& to, const std::vector<fs::path>& files,
                         ViaSchemas& via, int threads) {
  via.check_end(from, "the source " + from.id());
  std::vector<RelationHeader> headers;
  for (const fs::path& file : files)
    headers.push_back(with_file(file, [&] { return Relation::read_header(file); }));
  if (headers.front().from != from.id()) {
    throw Error(Error::Kind::kInvalid, files.front().string() + ": the relation maps from " +
                                           headers.front().from + ", but the source's schema is " +
                                           from.id());
  }
  for (size_t k = 0; k + 1 < files.size(); ++k) {
    if (headers[k].to != headers[k + 1].from) {
      throw Error(Error::Kind::kInvalid, "the chain does not connect: " + files[k].string() +
                                             " maps to " + headers[k].to +
                                             ", but the next relation " + files[k + 1].string() +
                                             " maps from " + headers[k + 1].from);
    }
  }
  if (headers.back().to != to.id()) {
    throw Error(Error::Kind::kInvalid,
                files.back().string() + ": the " +
                    (files.size() > 1 ? "chain's last relation" : "relation") + " maps to " +
                    headers.back().to + ", but the new schema is " + to.id());
  }

  RelationChain chain;
  chain.relation_files = files;
  // The schemas along the chain: from, the intermediate ones, to.
  std::vector<const Schema*> along{&from};
  chain.via.reserve(files.size());  // pointers into it stay valid
  for (size_t k = 0; k + 1 < files.size(); ++k) {
    const std::string& id = headers[k].to;
    if (id == from.id() || id == to.id()) {  // a chain through an end schema
      along.push_back(id == from.id() ? &from : &to);
      chain.via.push_back(*along.back());
      chain.via_files.emplace_back();
      continue;
    }
    if (const auto* given = via.take(id)) {
      chain.via.push_back(given->second);
      chain.via_files.push_back(given->first);
    } else {
      const SchemaSearch search = schema_search_path();
      try {
        chain.via.push_back(find_schema(id, search));
      } catch (const Error& e) {
        if (e.kind() != Error::Kind::kNotFound) throw;
        throw Error(Error::Kind::kNotFound, files[k].string() + ": the intermediate schema " + id +
                                                " of the chain was not found (looked in " +
                                                search_text(search) +
                                                "); name it with --via S.json");
      }
      chain.via_files.emplace_back();
    }
    along.push_back(&chain.via.back());
  }
  along.push_back(&to);
  for (size_t k = 0; k < files.size(); ++k) {
    chain.relations.push_back(with_file(
        files[k], [&] { return Relation::load_file(files[k], *along[k], *along[k + 1]); }));
  }
  if (files.size() > 1) {
    Relation composed = detail::compose(chain.relations[0], *along[0], *along[1],
                                        chain.relations[1], *along[2], threads);
    for (size_t k = 2; k < files.size(); ++k) {
      composed = detail::compose(composed, *along[0], *along[k], chain.relations[k], *along[k + 1],
                                 threads);
    }
    chain.composition = std::move(composed);
  }
  return chain;
}

namespace {

// The image of target pair `pair` under `relation` (from `from` to `to`), by the definition
// (Relation::accepts, rule by rule); the pairs are listed when there are at most `max_listed`.
IntermediatePairs image_of(const Relation& relation, const Schema& from, const Schema& to,
                           uint64_t pair, uint64_t max_listed) {
  std::vector<uint64_t> new_digits(to.features().size());
  to.decode_pair(pair, new_digits);
  IntermediatePairs out;
  out.schema = from.id();
  std::vector<std::vector<uint64_t>> sets(relation.rule_count());
  std::vector<uint64_t> old_digits(from.features().size(), 0);
  out.count = 1;
  for (size_t r = 0; r < relation.rule_count(); ++r) {
    const std::vector<size_t>& features = relation.rule_old_features(r);
    for (bool done = false; !done;) {
      if (relation.accepts(r, new_digits, old_digits)) {
        uint64_t offset = 0;
        for (size_t f : features) offset += old_digits[f] * from.pair_stride(f);
        sets[r].push_back(offset);
      }
      done = true;
      for (size_t k = features.size(); k-- > 0;) {
        if (++old_digits[features[k]] < from.features()[features[k]].size()) {
          done = false;
          break;
        }
        old_digits[features[k]] = 0;
      }
    }
    // The count saturates at max_listed + 1: beyond it only "more than" matters.
    out.count = std::min<uint64_t>(out.count * sets[r].size(), max_listed + 1);
  }
  if (out.count > max_listed) return out;
  std::vector<uint64_t> image{0};
  for (const auto& set : sets) {
    std::vector<uint64_t> next;
    for (uint64_t base : image)
      for (uint64_t offset : set) next.push_back(base + offset);
    image = std::move(next);
  }
  std::sort(image.begin(), image.end());
  out.pairs = std::move(image);
  return out;
}

}  // namespace

std::vector<IntermediatePairs> intermediate_pairs(const RelationChain& chain, const Schema& to,
                                                  uint64_t pair, int threads) {
  const size_t n = chain.relations.size();
  std::vector<IntermediatePairs> out(chain.via.size());
  if (n < 2) return out;
  out[n - 2] =
      image_of(chain.relations[n - 1], chain.via[n - 2], to, pair, kMaxListedIntermediatePairs);
  // The relations after via[j], composed (from via[j] to `to`), built from the back.
  std::optional<Relation> rest;
  for (size_t j = n - 2; j-- > 0;) {
    const Relation& after = rest ? *rest : chain.relations[n - 1];
    Relation composed =
        detail::compose(chain.relations[j + 1], chain.via[j], chain.via[j + 1], after, to, threads);
    rest = std::move(composed);
    out[j] = image_of(*rest, chain.via[j], to, pair, kMaxListedIntermediatePairs);
  }
  return out;
}

}  // namespace migration
}  // namespace qmigrate
