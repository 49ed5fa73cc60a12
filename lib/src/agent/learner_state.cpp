// Boost.Serialization of LearnerState (format described in learner_state.h).
#include "agent/learner_state.h"

#include <bit>
#include <cassert>
#include <cstring>
#include <istream>
#include <locale>
#include <sstream>
#include <string>

#include <boost/archive/archive_exception.hpp>
#include <boost/archive/text_iarchive.hpp>
#include <boost/archive/text_oarchive.hpp>
#include <boost/serialization/binary_object.hpp>
#include <boost/serialization/split_free.hpp>
#include <boost/serialization/tracking.hpp>
#include <boost/serialization/version.hpp>

#include "qmigrate/agent.h"
#include "qmigrate/error.h"

BOOST_CLASS_VERSION(qmigrate::agent::LearnerState, qmigrate::kLearnerRecordVersion)
BOOST_CLASS_TRACKING(qmigrate::agent::LearnerState, boost::serialization::track_never)

namespace qmigrate::agent {
namespace {

// Thrown inside load() for structural problems; turned into Error(kCorruption) by decode().
struct Malformed {
  std::string what;
};

// Every loaded length must fit in the record: each element takes at least one byte of text.
struct Limits {
  uint64_t max_length = 0;
};
thread_local Limits g_limits;

// Since version 3 the last field: a record cut after a number's first digits (which would read
// as another number) is found by its missing marker.
constexpr std::string_view kEndMarker = "end";

template <class Archive>
void save_double(Archive& ar, double x) {
  const uint64_t bits = std::bit_cast<uint64_t>(x);
  ar << bits;
}
template <class Archive>
void load_double(Archive& ar, double& x) {
  uint64_t bits = 0;
  ar >> bits;
  x = std::bit_cast<double>(bits);
}

template <class Archive>
void save_string(Archive& ar, const std::string& s) {
  const uint64_t length = s.size();
  ar << length;
  if (length > 0) ar << boost::serialization::make_binary_object(s.data(), s.size());
}
template <class Archive>
void load_string(Archive& ar, std::string& s, const char* field) {
  uint64_t length = 0;
  ar >> length;
  if (length > g_limits.max_length) {
    throw Malformed{std::string("the length of ") + field + " exceeds the record"};
  }
  s.assign(static_cast<size_t>(length), '\0');
  if (length > 0) ar >> boost::serialization::make_binary_object(s.data(), s.size());
}

template <class Archive>
void load_flag(Archive& ar, uint32_t& flag, const char* field) {
  ar >> flag;
  if (flag > 1) throw Malformed{std::string(field) + " is neither 0 nor 1"};
}

}  // namespace
}  // namespace qmigrate::agent

namespace boost::serialization {

template <class Archive>
void save(Archive& ar, const qmigrate::agent::LearnerState& s, unsigned /*version*/) {
  using namespace qmigrate::agent;
  save_string(ar, s.table_name);
  save_string(ar, s.schema_id);
  save_string(ar, s.table_hash);
  save_string(ar, s.from_table);
  ar << s.pair_count;
  ar << s.policy;
  save_double(ar, s.epsilon);
  save_double(ar, s.tau_scale);
  save_double(ar, s.tau_decay);
  save_double(ar, s.tau_floor);
  save_double(ar, s.alpha);
  save_double(ar, s.gamma);
  ar << s.seed;
  ar << s.uncertainty_enabled;
  save_double(ar, s.uncertainty_width_scale);
  save_double(ar, s.width_scale);
  ar << s.episodes;
  ar << s.steps;
  ar << s.in_episode;
  save_double(ar, s.episode_reward);
  save_string(ar, s.rng_state);
  // (versions 1 and 2 had the sparse visit counts here)
  ar << s.tau_clock;
  ar << s.reward_on_bad;
  save_double(ar, s.reward_min);
  save_double(ar, s.reward_max);
  ar << s.keep_intervals;
  ar << s.skipped_rewards;
  const uint64_t arrays = s.arrays.size();
  ar << arrays;
  for (const PayloadArray& a : s.arrays) {
    save_string(ar, a.name);
    ar << a.element_size;
    ar << a.elements;
    const uint64_t chunks = a.chunks.size();
    ar << chunks;
    for (const PayloadChunk& c : a.chunks) {
      ar << c.codec;
      ar << c.stored_bytes;
      ar << c.checksum;
    }
  }
  // (a later version's fields go here)
  save_string(ar, std::string(kEndMarker));  // always last
}

template <class Archive>
void load(Archive& ar, qmigrate::agent::LearnerState& s, unsigned version) {
  using namespace qmigrate::agent;
  if (version == 0 || version > qmigrate::kLearnerRecordVersion) {
    throw qmigrate::Error(qmigrate::Error::Kind::kUnsupported,
                          "layout version " + std::to_string(version) +
                              " is not known to this qmigrate (it reads versions 1 to " +
                              std::to_string(qmigrate::kLearnerRecordVersion) + ")");
  }
  load_string(ar, s.table_name, "table_name");
  load_string(ar, s.schema_id, "schema_id");
  load_string(ar, s.table_hash, "table_hash");
  load_string(ar, s.from_table, "from_table");
  ar >> s.pair_count;
  ar >> s.policy;
  load_double(ar, s.epsilon);
  load_double(ar, s.tau_scale);
  load_double(ar, s.tau_decay);
  load_double(ar, s.tau_floor);
  load_double(ar, s.alpha);
  load_double(ar, s.gamma);
  ar >> s.seed;
  load_flag(ar, s.uncertainty_enabled, "uncertainty_enabled");
  load_double(ar, s.uncertainty_width_scale);
  load_double(ar, s.width_scale);
  ar >> s.episodes;
  ar >> s.steps;
  load_flag(ar, s.in_episode, "in_episode");
  load_double(ar, s.episode_reward);
  load_string(ar, s.rng_state, "rng_state");
  if (version < 3) {
    uint64_t visited = 0;
    ar >> visited;
    if (visited > g_limits.max_length) throw Malformed{"the visit count list exceeds the record"};
    s.visited_pairs.resize(static_cast<size_t>(visited));
    s.visit_counts.resize(static_cast<size_t>(visited));
    for (uint64_t i = 0; i < visited; ++i) {
      ar >> s.visited_pairs[i];
      ar >> s.visit_counts[i];
    }
  }
  if (version >= 2) {
    ar >> s.tau_clock;
    ar >> s.reward_on_bad;
    load_double(ar, s.reward_min);
    load_double(ar, s.reward_max);
    load_flag(ar, s.keep_intervals, "keep_intervals");
    ar >> s.skipped_rewards;
  }
  if (version >= 3) {
    uint64_t arrays = 0;
    ar >> arrays;
    if (arrays > g_limits.max_length) throw Malformed{"the array list exceeds the record"};
    s.arrays.resize(static_cast<size_t>(arrays));
    for (PayloadArray& a : s.arrays) {
      load_string(ar, a.name, "an array name");
      ar >> a.element_size;
      ar >> a.elements;
      uint64_t chunks = 0;
      ar >> chunks;
      if (chunks > g_limits.max_length) throw Malformed{"a chunk list exceeds the record"};
      a.chunks.resize(static_cast<size_t>(chunks));
      for (PayloadChunk& c : a.chunks) {
        ar >> c.codec;
        ar >> c.stored_bytes;
        ar >> c.checksum;
      }
    }
  }
  // (a later version's fields go here)
  if (version >= 3) {  // always last
    std::string end;
    load_string(ar, end, "the end marker");
    if (end != kEndMarker) throw Malformed{"the record does not end with its end marker"};
  }
}

}  // namespace boost::serialization

BOOST_SERIALIZATION_SPLIT_FREE(qmigrate::agent::LearnerState)

namespace qmigrate::agent {

std::vector<std::byte> encode(const LearnerState& state) {
  assert(state.visited_pairs.empty());  // since version 3 the visit counts are an array
  std::ostringstream os;
  os.imbue(std::locale::classic());
  {
    boost::archive::text_oarchive archive(os);
    archive << state;
  }  // the archive's destructor finishes the stream
  const std::string text = std::move(os).str();
  std::vector<std::byte> bytes(text.size());
  std::memcpy(bytes.data(), text.data(), text.size());
  return bytes;
}

LearnerState decode(std::span<const std::byte> bytes, std::string_view origin) {
  const auto corrupt = [&](const std::string& why) {
    return Error(Error::Kind::kCorruption,
                 std::string(origin) + ": the learner record is damaged (" + why + ")");
  };
  std::string text(bytes.size(), '\0');
  if (!bytes.empty()) std::memcpy(text.data(), bytes.data(), bytes.size());
  std::istringstream is(std::move(text));
  is.imbue(std::locale::classic());
  LearnerState state;
  g_limits.max_length = bytes.size();
  try {
    boost::archive::text_iarchive archive(is);
    archive >> state;
  } catch (const Error& e) {
    throw Error(e.kind(), std::string(origin) + ": the learner record's " + e.what());
  } catch (const Malformed& e) {
    throw corrupt(e.what);
  } catch (const boost::archive::archive_exception& e) {
    if (e.code == boost::archive::archive_exception::unsupported_version ||
        e.code == boost::archive::archive_exception::unsupported_class_version) {
      throw Error(Error::Kind::kUnsupported,
                  std::string(origin) +
                      ": the learner record was written by a newer Boost.Serialization (" +
                      e.what() + ")");
    }
    throw corrupt(e.what());
  } catch (const std::exception& e) {
    throw corrupt(e.what());
  }
  is >> std::ws;
  if (!is.eof()) throw corrupt("trailing bytes after the archive");
  return state;
}

}  // namespace qmigrate::agent
