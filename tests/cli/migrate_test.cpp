// migrate through the real binary: the bundled crossroad upgrade checked against the meaning of
// its relation, output placement, lineage, multi-source fusion and --json.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

int lowest_bit(int x) {
  for (int i = 0; i < 31; ++i) {
    if (x & (1 << i)) return i + 1;
  }
  return 0;
}

class CrossroadMigration : public ::testing::Test {
 protected:
  void SetUp() override {
    q1 = write_crossroad1_csv(dir / "q1.csv", 42);
    const auto r =
        run({"import", dir.str("old.db"), "--schema",
             (kSourceDir / "schemas/crossroad-1.json").string(), "--csv", dir.str("q1.csv")});
    ASSERT_EQ(r.code, 0) << r;
  }
  json inspect_json(const std::vector<std::string>& args) {
    std::vector<std::string> a{"inspect"};
    a.insert(a.end(), args.begin(), args.end());
    a.push_back("--json");
    const auto r = run(a);
    EXPECT_EQ(r.code, 0) << r;
    return json::parse(r.out);
  }

  TempDir dir;
  std::vector<double> q1;
};

TEST_F(CrossroadMigration, ShortFormFindsTheBundledRelationAndComputesTheIntervals) {
  const std::string old_hash = inspect_json({dir.str("old.db"), "crossroad@1"})["content_hash"];
  // The short form, run in the repository so that ./migrations holds the relation.
  auto r = run({dir.str("old.db"), "schemas/crossroad-2.json", "--json"}, {kSourceDir, {}});
  ASSERT_EQ(r.code, 0) << r;
  const json report = json::parse(r.out);
  EXPECT_EQ(report["table"], "crossroad@2");
  EXPECT_EQ(report["stats"]["pairs"], 4194304);
  EXPECT_EQ(report["stats"]["covered"], 4194304);
  EXPECT_EQ(report["stats"]["conflicts"], 0);
  for (const char* t : {"load", "compute", "store", "total"})
    EXPECT_TRUE(report["timings"][t].is_number()) << t;

  // The old table is untouched and the new one sits beside it with its lineage.
  const json tables = inspect_json({dir.str("old.db")})["tables"];
  ASSERT_EQ(tables.size(), 2u);
  EXPECT_EQ(inspect_json({dir.str("old.db"), "crossroad@1"})["content_hash"], old_hash);
  const json detail = inspect_json({dir.str("old.db"), "crossroad@2"});
  const json lineage = detail["lineage"];
  EXPECT_EQ(lineage["kind"], "migration");
  EXPECT_EQ(lineage["target_schema"], "crossroad@2");
  EXPECT_EQ(lineage["tool"].get<std::string>().rfind("qmigrate ", 0), 0u);
  ASSERT_EQ(lineage["sources"].size(), 1u);
  EXPECT_EQ(lineage["sources"][0]["table"], "crossroad@1");
  EXPECT_EQ(lineage["sources"][0]["content_hash"], old_hash);
  EXPECT_EQ(lineage["format_version"], 1);
  EXPECT_EQ(lineage["sources"][0]["store"],
            fs::absolute(dir / "old.db").lexically_normal().string());
  ASSERT_EQ(lineage["sources"][0]["relations"].size(), 1u);
  EXPECT_EQ(lineage["sources"][0]["relations"][0]["text"],
            read_bytes(kSourceDir / "migrations/crossroad-1-to-2.json"));
  EXPECT_EQ(lineage["options"]["fuse"], "intersect");
  EXPECT_EQ(lineage["options"]["on_conflict"], "narrowest");
  EXPECT_EQ(lineage["stats"]["pairs"], 4194304);
  EXPECT_EQ(detail["coverage"]["covered"], 4194304);

  // By hand: a car in square 1 of the vertical lane (occ_v = 1) is dist_v = 1; one in square 6
  // only (occ_v = 32) is beyond the old sensor, dist_v = 0. Act C with green V is the old GH.
  const json row =
      inspect_json({dir.str("old.db"), "crossroad@2", "--state", "occ_v=1,occ_h=0,green=V"});
  ASSERT_EQ(row["actions"].size(), 2u);
  EXPECT_EQ(row["actions"][0]["action"], "act=C");
  EXPECT_EQ(row["actions"][0]["q"].get<double>(), q1[crossroad1_index(1, 0, 0, 1)]);
  const double n = q1[crossroad1_index(1, 0, 0, 2)], gv = q1[crossroad1_index(1, 0, 0, 0)];
  EXPECT_EQ(row["actions"][1]["lo"].get<double>(), std::min(n, gv));
  EXPECT_EQ(row["actions"][1]["hi"].get<double>(), std::max(n, gv));
  EXPECT_DOUBLE_EQ(row["actions"][1]["q"].get<double>(), (n + gv) / 2);
  const json far =
      inspect_json({dir.str("old.db"), "crossroad@2", "--state", "occ_v=32,occ_h=3,green=H"});
  EXPECT_EQ(far["actions"][0]["q"].get<double>(),
            q1[crossroad1_index(0, 1, 1, 0)]);  // C with green H: GV

  // Every pair, through export --npy of each field.
  for (const char* field : {"q", "lo", "hi", "sources"}) {
    r = run({"export", dir.str("old.db"), "crossroad@2", "--npy",
             dir.str(std::string(field) + ".npy"), "--field", field});
    ASSERT_EQ(r.code, 0) << r;
  }
  const auto q = read_npy_f8(dir / "q.npy"), lo = read_npy_f8(dir / "lo.npy"),
             hi = read_npy_f8(dir / "hi.npy"), sources = read_npy_f8(dir / "sources.npy");
  ASSERT_EQ(q.size(), 4194304u);
  ASSERT_EQ(sources.size(), 4194304u);
  size_t mismatches = 0;
  for (int occ_v = 0; occ_v < 1024; ++occ_v) {
    for (int occ_h = 0; occ_h < 1024; ++occ_h) {
      for (int g = 0; g < 2; ++g) {
        const int dv = lowest_bit(occ_v & 31), dh = lowest_bit(occ_h & 31);
        const size_t state = (size_t(occ_v) * 1024 + occ_h) * 2 + g;
        // act = C (0): the old command that switches to the other lane.
        const double c = q1[crossroad1_index(dv, dh, g, g == 0 ? 1 : 0)];
        // act = N (1): old N, or the old command for the lane that has green already.
        const double a = q1[crossroad1_index(dv, dh, g, 2)], b = q1[crossroad1_index(dv, dh, g, g)];
        const size_t pc = state * 2, pn = state * 2 + 1;
        if (lo[pc] != c || hi[pc] != c || q[pc] != c || sources[pc] != 1 ||
            lo[pn] != std::min(a, b) || hi[pn] != std::max(a, b) ||
            std::abs(q[pn] - (a + b) / 2) > 1e-15 || sources[pn] != 1) {
          ++mismatches;
        }
      }
    }
  }
  EXPECT_EQ(mismatches, 0u);
}

TEST_F(CrossroadMigration, OutputDbLeavesTheSourceFileUnchanged) {
  const std::string before = snapshot(dir / "old.db");
  auto r = run({"migrate", (kSourceDir / "schemas/crossroad-2.json").string(), "--from",
                dir.str("old.db"), "--relation",
                (kSourceDir / "migrations/crossroad-1-to-2.json").string(), "-o", dir.str("new.db"),
                "--name", "cam"});
  ASSERT_EQ(r.code, 0) << r;
  // Human output: one summary line naming the table, the coverage and the DB.
  EXPECT_NE(r.out.find("cam: 4194304 pairs, 100.0% covered, 0 conflicts"), std::string::npos) << r;
  EXPECT_NE(r.out.find("stored in " + dir.str("new.db")), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "old.db"), before);
  const json tables = inspect_json({dir.str("new.db")})["tables"];
  ASSERT_EQ(tables.size(), 1u);
  EXPECT_EQ(tables[0]["name"], "cam");
  EXPECT_EQ(tables[0]["migrated"], true);
  // An existing output name is refused without --replace, and nothing changes.
  const std::string out_before = snapshot(dir / "new.db");
  r = run({"migrate", (kSourceDir / "schemas/crossroad-2.json").string(), "--from",
           dir.str("old.db"), "-o", dir.str("new.db"), "--name", "cam"},
          {kSourceDir, {}});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("new.db"));
  EXPECT_NE(r.err.find("'cam' exists already"), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "new.db"), out_before);
  EXPECT_EQ(snapshot(dir / "old.db"), before);
}

// Two toy sources that disagree: intersect counts conflicts and falls back to the narrowest
// source (by default) or the hull; hull fuses to [min, max].
class MultiSource : public ::testing::Test {
 protected:
  void SetUp() override {
    for (int i = 0; i < 8; ++i) {
      qa.push_back(i);       // a.db: q = index
      qb.push_back(10 + i);  // b.db: q = 10 + index
    }
    write_toy1_csv(dir / "a.csv", qa);
    write_toy1_csv(dir / "b.csv", qb);
    ASSERT_EQ(run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                   dir.str("a.csv")})
                  .code,
              0);
    ASSERT_EQ(run({"import", dir.str("b.db"), "--schema", toy.schema1.string(), "--csv",
                   dir.str("b.csv")})
                  .code,
              0);
  }
  // Migrates with a.db via half.json and b.db via upper.json; returns the exported CSV rows.
  std::vector<std::vector<std::string>> migrate(const std::vector<std::string>& extra,
                                                json* report = nullptr) {
    std::vector<std::string> args{"migrate",    toy.schema2.string(),
                                  "--from",     dir.str("a.db"),
                                  "--relation", toy.half.string(),
                                  "--from",     dir.str("b.db:toy@1"),
                                  "--relation", toy.upper.string(),
                                  "-o",         dir.str("out.db"),
                                  "--replace",  "--json"};
    args.insert(args.end(), extra.begin(), extra.end());
    auto r = run(args);
    EXPECT_EQ(r.code, 0) << r;
    if (report) *report = json::parse(r.out);
    r = run({"export", dir.str("out.db"), "toy@2", "--csv", dir.str("out.csv")});
    EXPECT_EQ(r.code, 0) << r;
    return parse_csv(read_bytes(dir / "out.csv"));
  }

  TempDir dir;
  Toy toy = write_toy(dir.path());
  std::vector<double> qa, qb;
};

TEST_F(MultiSource, IntersectCountsConflictsAndFallsBackToTheNarrowestByDefault) {
  json report;
  const auto rows = migrate({}, &report);
  ASSERT_EQ(rows.size(), 17u);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"x", "act", "q", "lo", "hi", "sources"}));
  EXPECT_EQ(report["options"]["on_conflict"], "narrowest");
  EXPECT_EQ(report["stats"]["covered"], 16);
  EXPECT_EQ(report["stats"]["conflicts"], 8);
  EXPECT_EQ(report["stats"]["covered_by_source"], json({16, 8}));
  // x = 1, act = b: only a.db covers it (old x 0): q = a[1].
  EXPECT_EQ(rows[1 + 3], (std::vector<std::string>{"1", "b", "1", "1", "1", "1"}));
  // x = 5, act = a: a.db gives old x 2 (q 4), b.db old x 1 (q 12): a conflict; both intervals
  // are points, so the narrowest is the first source's [4, 4].
  EXPECT_EQ(rows[1 + 10], (std::vector<std::string>{"5", "a", "4", "4", "4", "2"}));
  const auto hull = migrate({"--on-conflict", "hull"}, &report);
  EXPECT_EQ(report["options"]["on_conflict"], "hull");
  EXPECT_EQ(hull[1 + 10], (std::vector<std::string>{"5", "a", "8", "4", "12", "2"}));
}

TEST_F(MultiSource, HullFusionAndEstimates) {
  json report;
  auto rows = migrate({"--fuse", "hull", "--estimate", "max"}, &report);
  EXPECT_EQ(report["stats"]["conflicts"], 0);
  EXPECT_EQ(report["options"]["fuse"], "hull");
  EXPECT_EQ(rows[1 + 10], (std::vector<std::string>{"5", "a", "12", "4", "12", "2"}));
  rows = migrate({"--fuse", "hull", "--estimate", "min"});
  EXPECT_EQ(rows[1 + 10][2], "4");
  rows = migrate({"--fuse", "hull", "--estimate", "mean"});
  EXPECT_EQ(rows[1 + 10][2], "8");
}

TEST_F(MultiSource, UncoveredPairsGetTheDefault) {
  // upper.json alone covers x >= 4 only.
  auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("b.db"), "--relation",
                toy.upper.string(), "--default", "-2.5", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["stats"]["covered"], 8);
  r = run({"export", dir.str("b.db"), "toy@2", "--csv", dir.str("out.csv")});
  ASSERT_EQ(r.code, 0) << r;
  const auto rows = parse_csv(read_bytes(dir / "out.csv"));
  EXPECT_EQ(rows[1], (std::vector<std::string>{"0", "a", "-2.5", "nan", "nan", "0"}));
  EXPECT_EQ(rows[16], (std::vector<std::string>{"7", "b", "17", "17", "17", "1"}));
}

TEST_F(MultiSource, RelationDiscoveryThroughTheEnvironment) {
  // No --relation: found by from/to in $QMIGRATE_MIGRATIONS (the first directory with a match).
  fs::create_directories(dir / "m1");
  fs::create_directories(dir / "m2");
  fs::copy_file(toy.upper, dir / "m2/upper.json");
  const RunOptions env{dir.path(), {{"QMIGRATE_MIGRATIONS", dir.str("m1") + ":" + dir.str("m2")}}};
  auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "-o", dir.str("out.db"),
                "--json"},
               env);
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["stats"]["covered"], 8);
  EXPECT_NE(json::parse(r.out)["sources"][0]["relation"].get<std::string>().find("m2/upper.json"),
            std::string::npos);
  // Two matches in one directory: an error that names both.
  fs::copy_file(toy.half, dir / "m2/half.json");
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--name", "x"}, env);
  EXPECT_ONE_LINE_ERROR(r, 1, "several relations from toy@1 to toy@2");
  EXPECT_NE(r.err.find("half.json, upper.json"), std::string::npos) << r;
  // No match anywhere: says where it looked.
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--name", "x"},
          {dir.path(), {{"QMIGRATE_MIGRATIONS", dir.str("m1")}}});
  EXPECT_ONE_LINE_ERROR(r, 1, "no relation and no chain of relations from toy@1 to toy@2");
  EXPECT_NE(r.err.find("./migrations"), std::string::npos) << r;
  EXPECT_NE(r.err.find(dir.str("m1")), std::string::npos) << r;
}

TEST_F(MultiSource, TableChoiceInADbWithSeveralTables) {
  // a.db gets a second toy@1 table: without :TABLE the choice is ambiguous and listed.
  ASSERT_EQ(run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                 dir.str("b.csv"), "--name", "other"})
                .code,
            0);
  const std::string before = snapshot(dir / "a.db");
  auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                toy.half.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("a.db"));
  EXPECT_NE(r.err.find("other (toy@1), toy@1 (toy@1)"), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db") + ":other", "--relation",
           toy.half.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["sources"][0]["table"], "other");
  // With one table of another schema beside it, the one the relation is from is chosen.
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("b.db"), "--relation",
           toy.half.string(), "--name", "again"});
  ASSERT_EQ(r.code, 0) << r;  // b.db: toy@1 only
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("b.db"), "--relation",
           toy.half.string(), "--name", "third"});
  ASSERT_EQ(r.code, 0)
      << r;  // b.db now holds toy@1 and again (toy@2): toy@1 is the relation's from
}

}  // namespace
}  // namespace qmigrate::cli_test
