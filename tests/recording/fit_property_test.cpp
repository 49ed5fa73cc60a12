// The counting fit (lib/src/recording/relation_check.cpp: slot tables, a first pass with lower
// bounds for wide candidates, a second pass for the ones that may still be chosen or listed)
// equals the fit as first written (fit_reference.cpp: hash maps over every candidate, one
// pass) on random schemas and random logs: the same relation text, byte for byte, and the same
// report. Also: the paired-log writer's rows read back as written.
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "fit_reference.h"
#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"
#include "qmigrate/relation_check.h"

namespace qmigrate {
namespace {

namespace fs = std::filesystem;

fs::path temp_path(const std::string& name) {
  return fs::temp_directory_path() / ("qmigrate-fit-" + std::to_string(::getpid()) + "-" + name);
}

// A schema of `domains` features (the last one the action): ints 0..d-1 or enums of d names.
std::string schema_json(const std::string& name, const std::string& prefix,
                        const std::vector<int>& domains, const std::vector<bool>& enums) {
  std::string features;
  auto feature = [&](size_t i) {
    std::string f = "{\"name\": \"" + prefix + std::to_string(i) + "\", ";
    if (enums[i]) {
      f += "\"type\": \"enum\", \"values\": [";
      for (int v = 0; v < domains[i]; ++v)
        f += (v ? ", \"" : "\"") + prefix + "v" + std::to_string(v) + "\"";
      f += "]}";
    } else {
      f += "\"type\": \"int\", \"min\": 0, \"max\": " + std::to_string(domains[i] - 1) + "}";
    }
    return f;
  };
  std::string state, action;
  for (size_t i = 0; i + 1 < domains.size(); ++i) state += (i ? ", " : "") + feature(i);
  action = feature(domains.size() - 1);
  return "{\"name\": \"" + name + "\", \"version\": 1, \"state\": [" + state + "], \"action\": [" +
         action + "]}";
}

struct RandomCase {
  Schema from, to;
  std::string log_text;
};

// Old features depend on new ones (some exactly, some noisily, some not at all), cells are
// sometimes missing, and some columns are absent, so that every branch of the choice is taken.
RandomCase random_case() {
  const int n_old = *rc::gen::inRange(2, 4);
  const int n_new = *rc::gen::inRange(2, 5);
  std::vector<int> dom_old, dom_new;
  std::vector<bool> enum_old, enum_new;
  for (int i = 0; i < n_old; ++i) {
    dom_old.push_back(*rc::gen::inRange(1, 5));
    enum_old.push_back(*rc::gen::arbitrary<bool>());
  }
  for (int i = 0; i < n_new; ++i) {
    dom_new.push_back(*rc::gen::element(1, 2, 3, 5, 12, 40));
    enum_new.push_back(*rc::gen::arbitrary<bool>());
  }
  RandomCase out{Schema::from_json(schema_json("o", "a", dom_old, enum_old), "old"),
                 Schema::from_json(schema_json("n", "b", dom_new, enum_new), "new"), ""};
  const int rows = *rc::gen::inRange(0, 400);
  const int missing_percent = *rc::gen::element(0, 0, 5, 30);
  const uint32_t seed = *rc::gen::arbitrary<uint32_t>();
  std::mt19937 rng(seed);
  // Which new features each old feature follows, and how noisily.
  std::vector<int> source(n_old), source2(n_old), noise(n_old);
  for (int i = 0; i < n_old; ++i) {
    source[i] = int(rng() % n_new);
    source2[i] = int(rng() % n_new);
    noise[i] = int(rng() % 4);  // 0: exact, 3: independent
  }
  std::vector<bool> column_old(n_old, true), column_new(n_new, true);
  if (*rc::gen::inRange(0, 4) == 0) column_old[rng() % n_old] = false;
  if (*rc::gen::inRange(0, 4) == 0) column_new[rng() % n_new] = false;
  std::string header = "t";
  for (int i = 0; i < n_old; ++i)
    if (column_old[i]) header += ",old.a" + std::to_string(i);
  for (int j = 0; j < n_new; ++j)
    if (column_new[j]) header += ",new.b" + std::to_string(j);
  out.log_text = header + "\n";
  auto text = [](const Feature& f, uint64_t d) { return f.value_text(d); };
  for (int r = 0; r < rows; ++r) {
    std::vector<uint64_t> nv(n_new), ov(n_old);
    for (int j = 0; j < n_new; ++j) nv[j] = rng() % uint64_t(dom_new[j]);
    for (int i = 0; i < n_old; ++i) {
      const uint64_t det = (nv[source[i]] + 3 * nv[source2[i]]) % uint64_t(dom_old[i]);
      ov[i] = int(rng() % 4) < noise[i] ? rng() % uint64_t(dom_old[i]) : det;
    }
    std::string line = std::to_string(r);
    for (int i = 0; i < n_old; ++i) {
      if (!column_old[i]) continue;
      line += ",";
      if (int(rng() % 100) >= missing_percent) line += text(out.from.features()[i], ov[i]);
    }
    for (int j = 0; j < n_new; ++j) {
      if (!column_new[j]) continue;
      line += ",";
      if (int(rng() % 100) >= missing_percent) line += text(out.to.features()[j], nv[j]);
    }
    out.log_text += line + "\n";
  }
  return out;
}

RC_GTEST_PROP(FitProperty, CountingFitEqualsTheReference, ()) {
  const RandomCase c = random_case();
  const fs::path log = temp_path("log.csv");
  std::ofstream(log) << c.log_text;
  RelationFitOptions options;
  options.min_count = uint64_t(*rc::gen::element(1, 1, 2, 3));
  options.holdout = *rc::gen::element(0.0, 0.0, 0.3);
  options.max_auto_features = size_t(*rc::gen::inRange(0, 3));
  options.first_pass_domain = uint64_t(*rc::gen::element(0, 1, 4, 30, 65536));
  if (*rc::gen::inRange(0, 3) == 0) {  // an explicit fit of old feature 0 from one or two new
    const size_t n_new = c.to.features().size();
    const size_t g = size_t(*rc::gen::inRange<int>(0, int(n_new)));
    FitRequest fit{{c.from.features()[0].name}, {c.to.features()[g].name}};
    if (*rc::gen::arbitrary<bool>() && n_new > 1)
      fit.new_features.push_back(c.to.features()[(g + 1) % n_new].name);
    options.fits.push_back(fit);
  }
  std::optional<RelationFitResult> got, want;
  std::string got_error, want_error;
  try {
    got = fit_relation(c.from, c.to, log, std::nullopt, "", options);
  } catch (const Error& e) {
    got_error = e.what();
  }
  try {
    want = reference::reference_fit_relation(c.from, c.to, log, std::nullopt, "", options);
  } catch (const Error& e) {
    want_error = e.what();
  }
  fs::remove(log);
  RC_ASSERT(got_error == want_error);
  if (!want) return;
  RC_ASSERT(got->relation_json == want->relation_json);
  RC_ASSERT(got->rows == want->rows);
  RC_ASSERT(got->kept_any == want->kept_any);
  RC_ASSERT(got->rules.size() == want->rules.size());
  for (size_t r = 0; r < want->rules.size(); ++r) {
    const FittedRule& a = got->rules[r];
    const FittedRule& b = want->rules[r];
    RC_ASSERT(a.old_features == b.old_features);
    RC_ASSERT(a.new_features == b.new_features);
    RC_ASSERT(a.automatic == b.automatic);
    RC_ASSERT(a.rows_used == b.rows_used);
    RC_ASSERT(a.combinations == b.combinations);
    RC_ASSERT(a.domain_coverage == b.domain_coverage);
    RC_ASSERT(a.holdout_rows == b.holdout_rows);
    RC_ASSERT(a.holdout_violations == b.holdout_violations);
    RC_ASSERT(a.candidates == b.candidates);
    // The same sums in another order.
    RC_ASSERT(std::abs(a.entropy_before - b.entropy_before) < 1e-9);
    RC_ASSERT(std::abs(a.entropy_after - b.entropy_after) < 1e-9);
  }
}

// The bounded first pass must not change a choice that only a second pass can make: a wide
// pair that determines the old feature while neither of its features does alone.
TEST(FitCounting, AWidePairChosenThroughTheSecondPass) {
  const Schema from = Schema::from_json(
      R"({"name": "o", "version": 1, "state": [{"name": "x", "type": "int", "min": 0, "max": 1}],
          "action": [{"name": "u", "type": "int", "min": 0, "max": 0}]})",
      "old");
  const Schema to = Schema::from_json(
      R"({"name": "n", "version": 1, "state": [{"name": "p", "type": "int", "min": 0, "max": 299},
          {"name": "q", "type": "int", "min": 0, "max": 299}],
          "action": [{"name": "v", "type": "int", "min": 0, "max": 0}]})",
      "new");
  const fs::path log = temp_path("xor.csv");
  {
    std::ofstream out(log);
    out << "old.x,new.p,new.q\n";
    std::mt19937 rng(5);
    for (int i = 0; i < 20000; ++i) {
      const int p = int(rng() % 4), q = int(rng() % 4);  // 16 of 90 000 pairs seen
      out << ((p ^ q) & 1) << "," << p << "," << q << "\n";
    }
  }
  RelationFitOptions options;
  options.first_pass_domain = 1000;  // p and q alone are counted, the pair is bounded
  const RelationFitResult got = fit_relation(from, to, log, std::nullopt, "", options);
  const RelationFitResult want =
      reference::reference_fit_relation(from, to, log, std::nullopt, "", options);
  fs::remove(log);
  EXPECT_EQ(got.relation_json, want.relation_json);
  ASSERT_EQ(got.rules.size(), 1u);
  EXPECT_EQ(got.rules[0].new_features, (std::vector<std::string>{"p", "q"}));
  EXPECT_EQ(got.rules[0].entropy_after, 0.0);
}

RC_GTEST_PROP(PairedLogWriterProperty, RowsReadBackAsWritten, ()) {
  const RandomCase c = random_case();
  const fs::path log = temp_path("written.csv");
  const int rows = *rc::gen::inRange(0, 50);
  std::vector<std::pair<uint64_t, uint64_t>> pairs;
  {
    PairedLogWriter writer(log, c.from, c.to);
    for (int r = 0; r < rows; ++r) {
      const uint64_t o = *rc::gen::inRange<uint64_t>(0, c.from.pair_count());
      const uint64_t n = *rc::gen::inRange<uint64_t>(0, c.to.pair_count());
      writer.write_pairs(o, n);
      pairs.emplace_back(o, n);
    }
    RC_ASSERT(writer.rows() == uint64_t(rows));
    writer.close();
  }
  PairedLogReader reader(log, c.from, c.to);
  PairedLogRow row;
  for (const auto& [o, n] : pairs) {
    RC_ASSERT(reader.next(row));
    RC_ASSERT(c.from.encode_pair(row.old_digits) == o);
    RC_ASSERT(c.to.encode_pair(row.new_digits) == n);
    for (uint8_t seen : row.old_observed) RC_ASSERT(seen == 1);
    for (uint8_t seen : row.new_observed) RC_ASSERT(seen == 1);
  }
  RC_ASSERT(!reader.next(row));
  fs::remove(log);
}

TEST(PairedLogWriter, BadRowsAndUnwritablePathsAreErrors) {
  const Schema s = Schema::from_json(
      R"({"name": "s", "version": 1, "state": [{"name": "x", "type": "int", "min": 0, "max": 2}],
          "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]})",
      "s");
  try {
    PairedLogWriter writer("/nonexistent-dir/log.csv", s, s);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kIo);
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/log.csv"), std::string::npos);
  }
  const fs::path log = temp_path("bad-rows.csv");
  PairedLogWriter writer(log, s, s);
  const std::vector<uint64_t> ok = {2, 1}, short_row = {1}, outside = {3, 0};
  EXPECT_THROW(writer.write(short_row, ok), Error);
  EXPECT_THROW(writer.write(ok, outside), Error);
  EXPECT_THROW(writer.write_pairs(6, 0), Error);  // 3 x 2 pairs
  writer.write(ok, ok);
  writer.close();
  EXPECT_EQ(writer.rows(), 1u);
  std::ifstream in(log);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text, "old.x,old.a,new.x,new.a\n2,R,2,R\n");
  fs::remove(log);
}

}  // namespace
}  // namespace qmigrate
