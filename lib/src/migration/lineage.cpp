// The lineage JSON: written in one shape (format_version 1, docs/lineage.md), read in that
// shape and in the two unversioned ones written before (format_version 0): qmigrate 0.1.0's,
// with each source's relation as sources[i].relation, and qlab 0.1.0's, with a top-level
// "relations" array parallel to "sources".
#include "qmigrate/lineage.h"

#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <system_error>

#include <nlohmann/json.hpp>

#include "common/json_parse.h"
#include "qmigrate/error.h"

namespace qmigrate {

namespace {

using Json = nlohmann::json;
using OrderedJson = nlohmann::ordered_json;

// Far above any real lineage (the relations are verbatim, and a relation file is small).
constexpr size_t kMaxLineageBytes = size_t{256} << 20;
constexpr size_t kMaxSources = 4096;
constexpr size_t kMaxChain = 64;

OrderedJson number_or_null(double v) {
  if (!std::isfinite(v)) return nullptr;
  return v;
}

OrderedJson stats_json(const TransferStats& s) {
  return {{"pairs", s.pairs},
          {"covered", s.covered},
          {"conflicts", s.conflicts},
          {"uncertainty_mean", number_or_null(s.uncertainty_mean)},
          {"uncertainty_max", number_or_null(s.uncertainty_max)},
          {"covered_by_source", s.covered_by_source}};
}

// Reads typed fields out of untrusted JSON; every failure names the origin and the JSON path.
class Reader {
 public:
  explicit Reader(std::string_view origin) : origin_(origin) {}

  [[noreturn]] void fail(const std::string& path, const std::string& what) const {
    throw Error(Error::Kind::kCorruption, origin_ + ": lineage " + path + " " + what);
  }

  static std::string type_of(const Json& j) {
    if (j.is_number_unsigned() || j.is_number_integer()) return "an integer";
    if (j.is_number_float()) return "a fractional number";
    return std::string("a") + (j.is_object() || j.is_array() ? "n " : " ") + j.type_name();
  }

  const Json& member(const Json& object, const std::string& path, const char* key) const {
    const auto it = object.find(key);
    if (it == object.end()) fail(path, "has no \"" + std::string(key) + "\"");
    return *it;
  }
  const Json* optional_member(const Json& object, const char* key) const {
    const auto it = object.find(key);
    return it == object.end() ? nullptr : &*it;
  }

  const Json& object(const Json& j, const std::string& path) const {
    if (!j.is_object()) fail(path, "is " + type_of(j) + ", not an object");
    return j;
  }
  const Json& array(const Json& j, const std::string& path, size_t max_size) const {
    if (!j.is_array()) fail(path, "is " + type_of(j) + ", not an array");
    if (j.size() > max_size)
      fail(path, "has " + std::to_string(j.size()) + " entries, more than the " +
                     std::to_string(max_size) + " a lineage may hold");
    return j;
  }
  std::string text(const Json& j, const std::string& path) const {
    if (!j.is_string()) fail(path, "is " + type_of(j) + ", not a string");
    return j.get<std::string>();
  }
  std::string text(const Json& object, const std::string& path, const char* key) const {
    return text(member(object, path, key), path + "." + key);
  }
  uint64_t count(const Json& j, const std::string& path, uint64_t max) const {
    if (!j.is_number_unsigned() && !(j.is_number_integer() && j.get<int64_t>() >= 0))
      fail(path, "is " + type_of(j) + ", not a count");
    const uint64_t v = j.get<uint64_t>();
    if (v > max) fail(path, "is " + std::to_string(v) + ", more than " + std::to_string(max));
    return v;
  }
  uint64_t count(const Json& object, const std::string& path, const char* key, uint64_t max) const {
    return count(member(object, path, key), path + "." + key, max);
  }
  // A number, or null for NaN (how JSON keeps a non-finite statistic).
  double number(const Json& object, const std::string& path, const char* key) const {
    const Json& j = member(object, path, key);
    if (j.is_null()) return std::numeric_limits<double>::quiet_NaN();
    if (!j.is_number()) fail(path + "." + key, "is " + type_of(j) + ", not a number");
    return j.get<double>();
  }
  template <class Enum>
  Enum name(const Json& object, const std::string& path, const char* key,
            std::optional<Enum> (*parse)(std::string_view)) const {
    const std::string value = text(object, path, key);
    const auto parsed = parse(value);
    if (!parsed) fail(path + "." + key, "names no known option: \"" + value + "\"");
    return *parsed;
  }

 private:
  std::string origin_;
};

LineageRelation read_relation(const Reader& r, const Json& j, const std::string& path) {
  r.object(j, path);
  LineageRelation rel{r.text(j, path, "file"), r.text(j, path, "text"), {}, {}};
  // Since qmigrate 0.3.0; absent in lineages written before.
  if (r.optional_member(j, "from")) rel.from = r.text(j, path, "from");
  if (r.optional_member(j, "to")) rel.to = r.text(j, path, "to");
  return rel;
}

LineageSchema read_schema(const Reader& r, const Json& j, const std::string& path) {
  r.object(j, path);
  return {r.text(j, path, "id"), r.text(j, path, "file"), r.text(j, path, "text")};
}

LineageOptions read_options(const Reader& r, const Json& j, const std::string& path) {
  r.object(j, path);
  LineageOptions o;
  o.fuse = r.name<Fusion>(j, path, "fuse", parse_fusion);
  o.on_conflict = r.name<ConflictPolicy>(j, path, "on_conflict", parse_conflict_policy);
  o.estimate = r.name<Estimate>(j, path, "estimate", parse_estimate);
  o.default_value = r.number(j, path, "default");
  if (!std::isfinite(o.default_value)) r.fail(path + ".default", "is not a finite number");
  return o;
}

TransferStats read_stats(const Reader& r, const Json& j, const std::string& path,
                         size_t source_count) {
  r.object(j, path);
  constexpr uint64_t kAny = std::numeric_limits<uint64_t>::max();
  TransferStats s;
  s.pairs = r.count(j, path, "pairs", kAny);
  s.covered = r.count(j, path, "covered", s.pairs);
  s.conflicts = r.count(j, path, "conflicts", s.covered);
  s.uncertainty_mean = r.number(j, path, "uncertainty_mean");
  s.uncertainty_max = r.number(j, path, "uncertainty_max");
  const std::string by_path = path + ".covered_by_source";
  const Json& by = r.array(r.member(j, path, "covered_by_source"), by_path, kMaxSources);
  if (by.size() != source_count)
    r.fail(by_path, "has " + std::to_string(by.size()) + " entries for " +
                        std::to_string(source_count) + " sources");
  for (size_t i = 0; i < by.size(); ++i)
    s.covered_by_source.push_back(r.count(by[i], by_path + "[" + std::to_string(i) + "]", s.pairs));
  return s;
}

// The sources of every shape; `qlab_relations` is the top-level array of qlab 0.1.0's shape.
std::vector<LineageSource> read_sources(const Reader& r, const Json& doc, int format_version) {
  const Json& list = r.array(r.member(doc, "$", "sources"), "$.sources", kMaxSources);
  const Json* qlab_relations = format_version == 0 ? r.optional_member(doc, "relations") : nullptr;
  if (qlab_relations) {
    r.array(*qlab_relations, "$.relations", kMaxSources);
    if (qlab_relations->size() != list.size())
      r.fail("$.relations", "has " + std::to_string(qlab_relations->size()) + " entries for " +
                                std::to_string(list.size()) + " sources");
  }
  std::vector<LineageSource> out;
  for (size_t i = 0; i < list.size(); ++i) {
    const std::string path = "$.sources[" + std::to_string(i) + "]";
    const Json& j = r.object(list[i], path);
    LineageSource s;
    s.store = r.text(j, path, format_version == 0 ? "db" : "store");
    s.table = r.text(j, path, "table");
    s.schema = r.text(j, path, "schema");
    s.content_hash = r.text(j, path, "content_hash");
    if (format_version >= 1) {
      const std::string chain_path = path + ".relations";
      const Json& chain = r.array(r.member(j, path, "relations"), chain_path, kMaxChain);
      for (size_t k = 0; k < chain.size(); ++k)
        s.relations.push_back(
            read_relation(r, chain[k], chain_path + "[" + std::to_string(k) + "]"));
      if (const Json* via = r.optional_member(j, "via")) {
        const std::string via_path = path + ".via";
        r.array(*via, via_path, kMaxChain);
        if (via->size() + 1 != s.relations.size())
          r.fail(via_path, "has " + std::to_string(via->size()) + " schemas for a chain of " +
                               std::to_string(s.relations.size()) + " relations");
        for (size_t k = 0; k < via->size(); ++k)
          s.via.push_back(read_schema(r, (*via)[k], via_path + "[" + std::to_string(k) + "]"));
      }
    } else if (qlab_relations) {
      s.relations.push_back(
          read_relation(r, (*qlab_relations)[i], "$.relations[" + std::to_string(i) + "]"));
    } else {
      s.relations.push_back(read_relation(r, r.member(j, path, "relation"), path + ".relation"));
    }
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace

std::string lineage_path(const std::filesystem::path& path) {
  std::error_code ec;
  const std::filesystem::path abs = std::filesystem::absolute(path, ec);
  return (ec ? path : abs).lexically_normal().string();
}

LineageOptions LineageOptions::of(const TransferOptions& options) {
  return {options.fuse, options.on_conflict, options.estimate, options.default_value};
}

std::string Lineage::to_json() const {
  if (!is_migration()) return other_json.empty() ? std::string("{}") : other_json;
  OrderedJson list = OrderedJson::array();
  for (const auto& s : sources) {
    OrderedJson chain = OrderedJson::array();
    for (const auto& rel : s.relations) {
      OrderedJson item = {{"file", rel.file}, {"text", rel.text}};
      if (!rel.from.empty()) item["from"] = rel.from;
      if (!rel.to.empty()) item["to"] = rel.to;
      chain.push_back(std::move(item));
    }
    OrderedJson source = {{"store", s.store},
                          {"table", s.table},
                          {"schema", s.schema},
                          {"content_hash", s.content_hash},
                          {"relations", chain}};
    if (!s.via.empty()) {
      OrderedJson via = OrderedJson::array();
      for (const auto& v : s.via) via.push_back({{"id", v.id}, {"file", v.file}, {"text", v.text}});
      source["via"] = std::move(via);
    }
    list.push_back(std::move(source));
  }
  const OrderedJson doc = {{"format_version", kLineageFormatVersion},
                           {"kind", kind},
                           {"target_schema", target_schema},
                           {"sources", list},
                           {"options",
                            {{"fuse", std::string(to_string(options.fuse))},
                             {"on_conflict", std::string(to_string(options.on_conflict))},
                             {"estimate", std::string(to_string(options.estimate))},
                             {"default", options.default_value}}},
                           {"tool", tool},
                           {"created", created},
                           {"stats", stats_json(stats)}};
  return doc.dump();
}

Lineage parse_lineage(std::string_view json_text, std::string_view origin) {
  const Reader r(origin);
  if (json_text.size() > kMaxLineageBytes) {
    throw Error(Error::Kind::kCorruption,
                std::string(origin) + ": the lineage is " + std::to_string(json_text.size()) +
                    " bytes, more than the " + std::to_string(kMaxLineageBytes) + " allowed");
  }
  // Nesting depth, duplicate keys and numbers out of range are refused while parsing.
  const Json doc = detail::parse_json(json_text, std::string(origin) + ": lineage");
  r.object(doc, "$");
  Lineage l;
  l.format_version = 0;
  if (const Json* v = r.optional_member(doc, "format_version"))
    l.format_version = static_cast<int>(r.count(*v, "$.format_version", 1000000));
  if (l.format_version > kLineageFormatVersion) {
    throw Error(Error::Kind::kUnsupported,
                std::string(origin) + ": the lineage has format version " +
                    std::to_string(l.format_version) + ", newer than this qmigrate reads (" +
                    std::to_string(kLineageFormatVersion) + "); use a newer qmigrate");
  }
  if (doc.empty()) return l;  // no lineage
  if (const Json* kind = r.optional_member(doc, "kind")) l.kind = r.text(*kind, "$.kind");
  if (const Json* tool = r.optional_member(doc, "tool")) l.tool = r.text(*tool, "$.tool");
  const char* created_key = l.format_version == 0 ? "time" : "created";
  if (const Json* created = r.optional_member(doc, created_key))
    l.created = r.text(*created, std::string("$.") + created_key);
  if (!l.is_migration()) {
    l.other_json = doc.dump();
    return l;
  }
  l.target_schema = r.text(doc, "$", "target_schema");
  l.sources = read_sources(r, doc, l.format_version);
  l.options = read_options(r, r.member(doc, "$", "options"), "$.options");
  l.stats = read_stats(r, r.member(doc, "$", "stats"), "$.stats", l.sources.size());
  return l;
}

}  // namespace qmigrate
