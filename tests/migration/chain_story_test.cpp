// The bundled two-step crossroad upgrade (camera first, then the actuator): a crossroad@1
// table migrated through migrations/crossroad-1-to-cam.json and
// migrations/crossroad-cam-to-2.json is, bit for bit, the table of the direct relation
// migrations/crossroad-1-to-2.json, for the default estimate and for the mean; the lineage
// names both steps and the intermediate schema.
#include <gtest/gtest.h>

#include <cstring>
#include <random>

#include "qmigrate/lineage.h"
#include "qmigrate/migration.h"
#include "qmigrate/table.h"
#include "toy.h"

namespace qmigrate::migration_test {
namespace {

const fs::path kRepo = QMIGRATE_SOURCE_DIR;

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

class CrossroadChain : public ToyDir {
 protected:
  void SetUp() override {
    ToyDir::SetUp();
    const Schema v1 = Schema::load_file(kRepo / "schemas/crossroad-1.json");
    QTable t{v1, {}, {}, {}, {}};
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> q(-10, 10);
    for (uint64_t i = 0; i < v1.pair_count(); ++i) t.q.push_back(q(rng));
    Store::open(dir / "old.db", Store::Access::kReadWrite).write("crossroad@1", t, "{}", {});
  }

  MigrationReport run(std::vector<fs::path> relations, const std::string& name, Estimate e) {
    MigrationRequest r;
    r.target = Schema::load_file(kRepo / "schemas/crossroad-2.json");
    r.sources.push_back({dir / "old.db", std::string("crossroad@1"), std::move(relations)});
    r.via = {kRepo / "schemas/crossroad-cam-1.json"};
    if (r.sources[0].relations.size() == 1) r.via.clear();
    r.options.estimate = e;
    r.output.table = name;
    MigrationReport report = migrate(r);  // streamed into the store: read back what it wrote
    report.table_data = Store::open(dir / "old.db", Store::Access::kReadOnly).read(name);
    return report;
  }
};

TEST_F(CrossroadChain, TheChainGivesTheDirectTable) {
  for (Estimate e : {Estimate::kMidrange, Estimate::kMean}) {
    const std::string suffix(to_string(e));
    MigrationReport chain = run({kRepo / "migrations/crossroad-1-to-cam.json",
                                 kRepo / "migrations/crossroad-cam-to-2.json"},
                                "chain-" + suffix, e);
    MigrationReport direct =
        run({kRepo / "migrations/crossroad-1-to-2.json"}, "direct-" + suffix, e);
    expand(chain.table_data);  // a no-op unless the migration was exact (compact form)
    expand(direct.table_data);
    EXPECT_TRUE(same_bits(chain.table_data.q, direct.table_data.q)) << suffix;
    EXPECT_TRUE(same_bits(chain.table_data.lo, direct.table_data.lo)) << suffix;
    EXPECT_TRUE(same_bits(chain.table_data.hi, direct.table_data.hi)) << suffix;
    EXPECT_EQ(chain.table_data.sources, direct.table_data.sources) << suffix;
    EXPECT_EQ(chain.stats.covered, direct.stats.covered);
    EXPECT_EQ(chain.written->content_hash, direct.written->content_hash) << suffix;

    const Lineage& l = chain.lineage;
    ASSERT_EQ(l.sources.size(), 1u);
    ASSERT_EQ(l.sources[0].relations.size(), 2u);
    EXPECT_EQ(l.sources[0].relations[0].to, "crossroad-cam@1");
    EXPECT_EQ(l.sources[0].relations[1].from, "crossroad-cam@1");
    ASSERT_EQ(l.sources[0].via.size(), 1u);
    EXPECT_EQ(l.sources[0].via[0].id, "crossroad-cam@1");
    EXPECT_EQ(l.sources[0].via[0].file, lineage_path(kRepo / "schemas/crossroad-cam-1.json"));
    // What was stored reads back the same.
    const Lineage stored = parse_lineage(l.to_json());
    EXPECT_EQ(stored.sources[0].via[0].text, l.sources[0].via[0].text);
    EXPECT_EQ(stored.sources[0].relations[1].to, "crossroad@2");
  }
}

}  // namespace
}  // namespace qmigrate::migration_test
