// Internal: a chain of two relations composed into one equivalent relation (docs/reference.md,
// "Chains"). The image of a target pair t under R1 then R2 is the set of old pairs o for which
// some intermediate pair m lies in R2's image of t with o in R1's image of m; each old pair
// counts once, however many intermediate pairs reach it.
//
// The composition works rule by rule where the rules allow it. The rules of both relations form
// a bipartite graph (an R1 rule is joined to the R2 rules that relate the intermediate features
// it reads); each connected component becomes one rule of the result, whose value set depends
// only on the target features its R2 rules read. Since the intermediate pairs of an image are a
// product over R2's rules and each R1 rule reads the features of its component only, the union
// over intermediate pairs of a product of R1 sets is the product, over components, of the
// unions within each component: exact for any relations. When every R1 rule reads the features
// of one R2 rule that no other R1 rule reads (an upgrade that changes one sensor at a time), the
// components are single rule pairs and the work is that of tabulating the two relations. When
// rules share intermediate features, the component is larger and is composed per distinct
// combination of its R2 value sets by enumerating its intermediate tuples (the general path),
// with the work and the result bounded by ComposeLimits.
#pragma once

#include <cstdint>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"

namespace qmigrate::detail {

struct ComposeLimits {
  // The most rows (target projection, old tuple) the composed rules may hold; each costs 32
  // bytes. Default: 2^24 (512 MiB).
  uint64_t max_rows = uint64_t{1} << 24;
  // The most intermediate tuples and old tuples enumerated. Default: 2^32.
  uint64_t max_work = uint64_t{1} << 32;
};

// `first` relates `old` to `mid`, `second` relates `mid` to `target` (the schemas they were
// loaded with). The result relates `old` to `target`; its rules are `table` rules (or `any`
// where a component relates every old tuple to every target pair), text() is empty and
// origin() is "FIRST then SECOND". Throws Error (kInvalid) when the ids do not connect,
// (kUnsupported) when the composition exceeds `limits`, and the evaluation errors of tabulating
// either relation.
Relation compose(const Relation& first, const Schema& old, const Schema& mid,
                 const Relation& second, const Schema& target, int threads,
                 const ComposeLimits& limits = {});

}  // namespace qmigrate::detail
