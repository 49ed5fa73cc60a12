#include "relation/predicate_solver.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

namespace qmigrate::detail {
namespace {

using i128 = SolverWide;
__extension__ typedef unsigned __int128 u128;
constexpr int kAll = -1;  // a node: every value
// The most alternatives a value of ?: keeps (nested ?: multiply them).
constexpr size_t kMaxAlternatives = 8;
constexpr int kNone = -2;  // a node: no value (a path on which the value is false)

// One feature's ranges (boxes of one range each) sorted and merged where they overlap or touch.
template <class Boxes>
void disjoint_ranges(Boxes& ranges) {
  std::sort(ranges.begin(), ranges.end());
  size_t kept = 0;
  for (size_t k = 0; k < ranges.size(); ++k) {
    if (kept > 0 && ranges[k][0].first <= ranges[kept - 1][0].second + 1) {
      ranges[kept - 1][0].second = std::max(ranges[kept - 1][0].second, ranges[k][0].second);
    } else {
      if (kept != k) ranges[kept] = std::move(ranges[k]);
      ++kept;
    }
  }
  ranges.resize(kept);
}

bool fits(i128 v) {
  return v >= std::numeric_limits<int64_t>::min() && v <= std::numeric_limits<int64_t>::max();
}
// Whether a op b faults at no value of a in `a` (nullopt: unknown) and of b in `b`, as the VM
// faults (predicate.h): + - * << that overflow, a zero divisor, INT64_MIN / -1, a shift count or
// bit() index outside 0..63.
bool faults_nowhere(OpCode op, const std::optional<std::pair<i128, i128>>& a,
                    std::pair<i128, i128> b) {
  const auto [b_lo, b_hi] = b;
  switch (op) {
    case OpCode::kDiv:
      if (b_lo <= 0 && b_hi >= 0) return false;
      return b_lo > -1 || b_hi < -1 || (a && a->first > std::numeric_limits<int64_t>::min());
    case OpCode::kMod:
      return b_lo > 0 || b_hi < 0;
    case OpCode::kShr:
    case OpCode::kBit:
      return b_lo >= 0 && b_hi <= 63;
    case OpCode::kShl:
      return b_lo >= 0 && b_hi <= 63 && a && fits(a->first * (i128{1} << int(b_hi))) &&
             fits(a->second * (i128{1} << int(b_hi)));
    case OpCode::kAdd:
      return a && fits(a->first + b_lo) && fits(a->second + b_hi);
    case OpCode::kSub:
      return a && fits(a->first - b_hi) && fits(a->second - b_lo);
    case OpCode::kMul:
      return a && fits(a->first * b_lo) && fits(a->first * b_hi) && fits(a->second * b_lo) &&
             fits(a->second * b_hi);
    default:
      return false;
  }
}

// a / b, rounded down or up. In int64 where both fit (a 128-bit division is a library call, and
// the preimage of a product takes two per projection).
template <bool kUp>
i128 rounded_div(i128 a, i128 b) {
  if (fits(a) && fits(b) && b != -1) {
    const auto x = int64_t(a), y = int64_t(b);
    const int64_t q = x / y;
    return x % y != 0 && ((x < 0) == (y < 0)) == kUp ? q + (kUp ? 1 : -1) : q;
  }
  const i128 q = a / b;
  return a % b != 0 && ((a < 0) == (b < 0)) == kUp ? q + (kUp ? 1 : -1) : q;
}
i128 floor_div(i128 a, i128 b) { return rounded_div<false>(a, b); }
i128 ceil_div(i128 a, i128 b) { return rounded_div<true>(a, b); }
// floor(sqrt(v)) and ceil(sqrt(v)) for v in [0, INT64_MAX]: a double's root, corrected exactly.
i128 floor_sqrt(i128 v) {
  i128 r = i128(std::sqrt(double(v)));
  while (r * r > v) --r;
  while ((r + 1) * (r + 1) <= v) ++r;
  return r;
}
i128 ceil_sqrt(i128 v) {
  const i128 r = floor_sqrt(v);
  return r * r == v ? r : r + 1;
}

// The x in [in_lo, in_hi] with x % m in [lo, hi] (m > 0; the remainder takes x's sign), as one
// run per period of m that holds some: x = q * m + r, q truncated toward zero.
void mod_preimage(i128 lo, i128 hi, i128 m, i128 in_lo, i128 in_hi,
                  CandidateSolver::WideRanges& out) {
  // The x in [from, to], all of one sign, whose remainder is in [r_lo, r_hi].
  const auto periods = [&](i128 from, i128 to, i128 r_lo, i128 r_hi) {
    if (from > to || r_lo > r_hi) return;
    if (r_hi - r_lo == m - 1) {  // every remainder of that sign
      out.emplace_back(from, to);
      return;
    }
    for (i128 q = from / m; q <= to / m; ++q)
      if (const i128 a = std::max(q * m + r_lo, from), b = std::min(q * m + r_hi, to); a <= b)
        out.emplace_back(a, b);
  };
  periods(std::max(in_lo, i128{0}), in_hi, std::max(lo, i128{0}), std::min(hi, m - 1));
  periods(in_lo, std::min(in_hi, i128{-1}), std::max(lo, 1 - m), std::min(hi, i128{0}));
}

// The x with x ^ c in [lo, hi] (within int64): [lo, hi] as aligned blocks of the offset-binary
// order (v ^ 2^63 as unsigned, which orders as v does), each of which is the image of a block of
// x under ^ c, so at most 128 runs.
void xor_preimage(i128 lo, i128 hi, int64_t c, CandidateSolver::WideRanges& out) {
  constexpr uint64_t kSign = uint64_t{1} << 63;
  const auto offset = [](i128 v) { return u128(uint64_t(int64_t(v)) ^ kSign); };
  const auto value = [](u128 u) { return i128{int64_t(uint64_t(u) ^ kSign)}; };
  for (u128 from = offset(lo), to = offset(hi); from <= to;) {
    int bits = from == 0 ? 64 : __builtin_ctzll(uint64_t(from));
    while (from + (u128{1} << bits) - 1 > to) --bits;
    const u128 size = u128{1} << bits;
    const u128 base = u128((uint64_t(from) ^ uint64_t(c)) & ~uint64_t(size - 1));
    out.emplace_back(value(base), value(base + size - 1));
    from += size;
  }
}

// What the abstract interpretation knows of a stack value.
struct Abs {
  enum class Kind { kOld, kTerm, kBool, kAlt, kOther } kind = Kind::kOther;
  int chain = -1;              // kOld: old feature `slot` through chains_[chain] (-1: none)
  size_t slot = 0;             // kOld
  CandidateSolver::Term term;  // kTerm
  int node = kAll;             // kBool: a superset of the values for which it is true
  // Pure: computed from constants and at most the free old feature `pure_slot` (-1: constants
  // alone) by the code from `from` up to the instruction that made it, without jumps, so it can
  // be tabulated over that feature's domain.
  bool pure = false;
  int pure_slot = -1;
  size_t from = 0;
  // kAlt: the value is one of these (kOld or kTerm), the branches of a ?: (`old.b > new.b ?
  // old.b - new.b : new.b - old.b`), so a comparison of it holds where one of theirs does.
  std::vector<Abs> alts = {};
  int guard = kAll;  // an alternative: where it is the value (a superset)
  // kBool: node is one comparison of this value, so where it fails is the flipped comparison's
  bool single = false;
};

// The index of a function whose value at domain value first + i is values[i]: the values
// grouped by result, each group as its runs of consecutive values.
CandidateSolver::Index index_of(const std::vector<int64_t>& values, int64_t first) {
  std::vector<uint32_t> order(values.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = uint32_t(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](uint32_t x, uint32_t y) { return values[x] < values[y]; });
  CandidateSolver::Index index;
  index.first = first;
  for (const uint32_t offset : order) {
    const int64_t key = values[offset];
    if (index.keys.empty() || index.keys.back() != key) {
      index.keys.push_back(key);
      index.group_begin.push_back(uint32_t(index.runs.size()));
    } else if (index.runs.back().second + 1 == offset) {
      index.runs.back().second = offset;  // the group's values ascend within it
      continue;
    }
    index.runs.emplace_back(offset, offset);
  }
  index.group_begin.push_back(uint32_t(index.runs.size()));
  return index;
}

// A path reaching a jump target: the stack there and what it contributes to the truth of the
// top (kNone on the short-circuit path of &&, whose value is false).
struct Arrival {
  std::vector<Abs> stack;
  int contribution = kAll;
  bool pops = false;  // from kJumpIfFalsePop: the top is not a value of the construct
  int guard = kAll;   // where this path is taken (a superset): its guards
  int fails = kAll;   // from kJumpIfFalsePop: where its condition fails (a superset)
};

// Code in (from, to] runs only when `node` holds: the right operand of && and the then-branch
// of ?: (up to its jump target).
struct Guard {
  size_t from, to;
  int node;
};

}  // namespace

class SolverBuilder {
 public:
  using Node = CandidateSolver::Node;
  using Term = CandidateSolver::Term;
  using Step = CandidateSolver::Step;

  SolverBuilder(const Program& program, std::span<const CandidateSolver::Range> domains,
                std::span<const CandidateSolver::Range> new_domains,
                std::optional<size_t> free_slot, std::span<const size_t> ranged)
      : program_(program) {
    solver_.domains_.assign(domains.begin(), domains.end());
    for (const auto& [lo, hi] : domains) solver_.whole_.emplace_back(lo, hi);
    solver_.new_domains_.assign(new_domains.begin(), new_domains.end());
    solver_.hoisted_base_ = program.hoisted_base;
    solver_.free_slot_ = free_slot;
    solver_.ranged_.assign(domains.size(), false);
    for (const size_t slot : ranged) solver_.ranged_[slot] = true;
  }

  std::optional<CandidateSolver> build() {
    const std::vector<Instr>& code = program_.code;
    const size_t n = code.size();
    std::vector<Abs> stack;
    bool reachable = true;
    std::map<size_t, std::vector<Arrival>> pending;
    for (size_t pc = 0; pc <= n; ++pc) {
      if (auto it = pending.find(pc); it != pending.end()) {
        std::vector<Arrival> arrivals = std::move(it->second);
        pending.erase(it);
        if (reachable && !stack.empty())
          arrivals.push_back({stack, guarded(pc, truth(stack.back())), false, guarded(pc, kAll)});
        else if (reachable)
          return std::nullopt;
        if (!merge(arrivals, stack, pc)) return std::nullopt;
        // The guards of the jumps to here held on the paths that arrived, not on the merged value
        // (an instruction at pc is not in them: `a || (b && c) || d` must keep `a`).
        std::erase_if(guards_, [&](const Guard& g) { return g.to <= pc; });
        reachable = true;
      }
      if (pc == n) break;
      if (!reachable) continue;  // dead code between an unconditional jump and its target
      if (!step(code[pc], pc, stack, pending, reachable)) return std::nullopt;
    }
    if (!reachable || stack.size() != 1 || !pending.empty()) return std::nullopt;
    const int root = truth(stack.back());
    if (root == kAll) return std::nullopt;  // nothing bounds an old feature
    solver_.root_ = root;
    return std::move(solver_);
  }

 private:
  int add(Node node) {
    solver_.nodes_.push_back(node);
    return int(solver_.nodes_.size() - 1);
  }
  int conj(int a, int b) {
    if (a == kNone || b == kNone) return kNone;
    if (a == kAll) return b;
    if (b == kAll || a == b) return a;
    return add(Node{Node::Kind::kAnd, OpCode::kEq, -1, {}, a, b, {}});
  }
  int disj(int a, int b) {
    if (a == kNone) return b;
    if (b == kNone) return a;
    if (a == kAll || b == kAll) return kAll;
    if (a == b) return a;
    return add(Node{Node::Kind::kOr, OpCode::kEq, -1, {}, a, b, {}});
  }
  // Where v is true (nonzero, as the jumps test it): a kBool's node, or a test of a term whose
  // value is known at the projection (a hoisted condition on new features, a given feature).
  int truth(const Abs& v) {
    if (v.kind == Abs::Kind::kBool || v.kind == Abs::Kind::kAlt) return v.node;
    if (v.kind == Abs::Kind::kTerm) return test(OpCode::kNe, v.term, Term{Term::Kind::kConst, 0});
    return kAll;
  }
  // The node `a op b` of two terms: their values at the projection decide it.
  int test(OpCode op, const Term& a, const Term& b) {
    if (ranged(a) || ranged(b)) return kAll;  // no value, only a range
    return add(Node{Node::Kind::kTest, op, -1, a, -1, -1, b});
  }
  // `node` on a path at pc, within every guard that holds there.
  int guarded(size_t pc, int node) {
    int out = node;
    for (const Guard& g : guards_)
      if (g.from < pc && pc <= g.to) out = conj(out, g.node);
    return out;
  }

  // The stack at a jump target from every path that reaches it.
  bool merge(std::vector<Arrival>& arrivals, std::vector<Abs>& stack, size_t pc) {
    if (arrivals.size() == 1 && arrivals[0].pops) {  // the else branch of ?:
      stack = std::move(arrivals[0].stack);
      // Reached from its condition's jump alone, it runs, up to the then branch's jump past it,
      // where the condition fails (known when it is one comparison).
      const std::vector<Instr>& code = program_.code;
      if (arrivals[0].fails != kAll && pc > 0 && code[pc - 1].op == OpCode::kJump &&
          code[pc - 1].arg > int64_t(pc))
        guards_.push_back({pc - 1, size_t(code[pc - 1].arg), arrivals[0].fails});
      return true;
    }
    const size_t depth = arrivals[0].stack.size();
    bool boolean = true;
    int truth_set = kNone;
    for (const Arrival& a : arrivals) {
      if (a.pops || a.stack.size() != depth || depth == 0) return false;
      const Abs::Kind kind = a.stack.back().kind;
      boolean = boolean && kind != Abs::Kind::kOld;
      truth_set = disj(truth_set, a.contribution);
    }
    // Values of old features (or terms) on every path: one of them.
    Abs alternatives{Abs::Kind::kAlt, -1, 0, {}, kAll};
    for (const Arrival& a : arrivals) {
      const Abs& top = a.stack.back();
      if (top.kind == Abs::Kind::kAlt) {
        for (Abs alt : top.alts) {
          alt.guard = conj(alt.guard, a.guard);
          alternatives.alts.push_back(std::move(alt));
        }
      } else if (top.kind == Abs::Kind::kOld || top.kind == Abs::Kind::kTerm) {
        alternatives.alts.push_back(top);
        alternatives.alts.back().guard = a.guard;
      } else {
        alternatives.kind = Abs::Kind::kOther;
      }
    }
    if (alternatives.alts.size() > kMaxAlternatives) alternatives.kind = Abs::Kind::kOther;
    // As a truth value (the paths' contributions), it is what a kBool would be.
    const int truth_node = truth_set == kNone ? kAll : truth_set;
    alternatives.node = truth_node;
    stack = std::move(arrivals[0].stack);
    if (alternatives.kind == Abs::Kind::kAlt) {
      stack.back() = std::move(alternatives);
    } else {
      stack.back() = boolean ? Abs{Abs::Kind::kBool, -1, 0, {}, truth_node} : Abs{};
    }
    return true;
  }

  // The values a term takes: a constant's, a new or given feature's domain, an expression's
  // range, a hoisted subexpression's (hoisted_range()).
  std::optional<std::pair<i128, i128>> term_range(const Term& term) {
    if (term.kind == Term::Kind::kConst) return std::pair<i128, i128>{term.value, term.value};
    if (term.kind == Term::Kind::kHoisted) return hoisted_range(size_t(term.value));
    if (term.kind == Term::Kind::kRanged) {
      const auto& d = solver_.domains_[size_t(term.value)];
      return std::pair<i128, i128>{d.first, d.second};
    }
    if (term.kind == Term::Kind::kExpr) {
      const CandidateSolver::Expr& e = solver_.exprs_[size_t(term.value)];
      return std::pair<i128, i128>{e.lo, e.hi};
    }
    if (term.kind == Term::Kind::kSlot && term.value >= 0 &&
        size_t(term.value) < solver_.domains_.size() && solver_.is_input(size_t(term.value))) {
      const auto& d = solver_.domains_[size_t(term.value)];
      return std::pair<i128, i128>{d.first, d.second};
    }
    const size_t first_new = solver_.domains_.size();
    if (term.kind == Term::Kind::kSlot && term.value >= int64_t(first_new) &&
        size_t(term.value) - first_new < solver_.new_domains_.size()) {
      const auto& d = solver_.new_domains_[size_t(term.value) - first_new];
      return std::pair<i128, i128>{d.first, d.second};
    }
    return std::nullopt;
  }

  // The values hoisted subexpression h takes where it does not fault (a projection where one
  // faults is enumerated in full), found by running it at every combination of the new features
  // it reads: nullopt when those are more than the builder's budget of kMaxHoistedRuns, or when
  // it faults at all of them. Computed once per subexpression.
  std::optional<std::pair<i128, i128>> hoisted_range(size_t h) {
    if (h >= program_.hoisted.size()) return std::nullopt;
    if (hoisted_ranges_.size() < program_.hoisted.size())
      hoisted_ranges_.resize(program_.hoisted.size());
    if (hoisted_ranges_[h]) return *hoisted_ranges_[h];
    std::optional<std::pair<i128, i128>>& range = hoisted_ranges_[h].emplace();
    const Program& code = program_.hoisted[h];
    const size_t first_new = solver_.domains_.size();
    std::vector<size_t> reads;
    for (const Instr& in : code.code)
      if (in.op == OpCode::kLoad) reads.push_back(size_t(in.arg));
    std::sort(reads.begin(), reads.end());
    reads.erase(std::unique(reads.begin(), reads.end()), reads.end());
    i128 count = 1;
    for (const size_t slot : reads) {
      if (slot < first_new || slot - first_new >= solver_.new_domains_.size()) return range;
      const auto& d = solver_.new_domains_[slot - first_new];
      count *= i128{d.second} - d.first + 1;
      if (count > i128{kMaxHoistedRuns - hoisted_runs_}) return range;
    }
    hoisted_runs_ += uint64_t(count);
    std::vector<int64_t> slots(program_.slot_count(), 0);
    for (const size_t slot : reads) slots[slot] = solver_.new_domains_[slot - first_new].first;
    for (;;) {
      try {
        const i128 v = code.run(slots.data(), nullptr);
        range = range ? std::pair<i128, i128>{std::min(range->first, v), std::max(range->second, v)}
                      : std::pair<i128, i128>{v, v};
      } catch (const EvalFault&) {
      }
      size_t k = 0;  // the next combination, the first feature fastest
      for (; k < reads.size(); ++k) {
        const auto& d = solver_.new_domains_[reads[k] - first_new];
        if (slots[reads[k]] < d.second) {
          ++slots[reads[k]];
          break;
        }
        slots[reads[k]] = d.first;
      }
      if (k == reads.size()) return range;
    }
  }
  static constexpr uint64_t kMaxHoistedRuns = uint64_t{1} << 18;

  // A new chain: `base` (or old.X itself) followed by `op c`; false when it may fault for some
  // value of the old feature and of c.
  bool extend(const Abs& base, Step step, Abs& out) {
    CandidateSolver::Chain chain = chain_or_fresh(base);
    const auto by = term_range(step.by);
    if (!by) return false;
    if (ranged(step.by) && step.op != OpCode::kAdd && step.op != OpCode::kSub &&
        step.op != OpCode::kNeg)
      return false;  // only a sum or a difference is bounded for every value in a range
    const i128 lo = chain.out_lo, hi = chain.out_hi, c = by->first, c_hi = by->second;
    if ((step.op == OpCode::kDiv || step.op == OpCode::kMod || step.op == OpCode::kShl ||
         step.op == OpCode::kShr) &&
        !faults_nowhere(step.op, std::pair{lo, hi}, *by))
      return false;  // the sums and products are checked by the range they give, below
    i128 a = 0, b = 0;
    switch (step.op) {
      case OpCode::kAdd:
        a = lo + c, b = hi + c_hi;
        break;
      case OpCode::kSub:
        a = lo - c_hi, b = hi - c;
        break;
      case OpCode::kNeg:  // c - x
        a = c - hi, b = c_hi - lo;
        break;
      case OpCode::kAbs:  // faults only on INT64_MIN
        if (lo == std::numeric_limits<int64_t>::min()) return false;
        a = lo >= 0 ? lo : (hi <= 0 ? -hi : 0);
        b = std::max(lo < 0 ? -lo : lo, hi < 0 ? -hi : hi);
        break;
      case OpCode::kMin:  // never faults
        a = std::min(lo, c), b = std::min(hi, c_hi);
        break;
      case OpCode::kMax:
        a = std::max(lo, c), b = std::max(hi, c_hi);
        break;
      case OpCode::kMul:  // the extremes are at the corners (of a square, 0 between them)
        if (step.square) {
          a = lo <= 0 && hi >= 0 ? 0 : std::min(lo * lo, hi * hi);
          b = std::max(lo * lo, hi * hi);
          break;
        }
        a = std::min({lo * c, lo * c_hi, hi * c, hi * c_hi});
        b = std::max({lo * c, lo * c_hi, hi * c, hi * c_hi});
        break;
      case OpCode::kDiv:  // monotone in x, and in c of one sign: the extremes at the corners
        a = std::min({lo / c, lo / c_hi, hi / c, hi / c_hi});
        b = std::max({lo / c, lo / c_hi, hi / c, hi / c_hi});
        break;
      case OpCode::kMod: {  // |x % c| < |c|, with x's sign; the preimage is a run per period
        const i128 most = std::max(c < 0 ? -c : c, c_hi < 0 ? -c_hi : c_hi);
        const i128 least = std::min(c < 0 ? -c : c, c_hi < 0 ? -c_hi : c_hi);
        if ((hi - lo) / least + 2 > i128{CandidateSolver::kMaxRuns}) return false;
        a = lo < 0 ? std::max(lo, 1 - most) : 0;
        b = hi > 0 ? std::min(hi, most - 1) : 0;
        break;
      }
      case OpCode::kBitXor: {  // never faults; x and c in [-2^w, 2^w) give x ^ c there too
        int w = 0;
        for (const i128 v : {lo, hi, c, c_hi})
          while (v < -(i128{1} << w) || v >= (i128{1} << w)) ++w;
        a = lo < 0 || c < 0 ? -(i128{1} << w) : 0;
        b = (i128{1} << w) - 1;
        break;
      }
      case OpCode::kShl: {  // x * 2^c, monotone in x and, for x of one sign, in c: the corners
        const i128 p = i128{1} << int(c), p_hi = i128{1} << int(c_hi);
        a = std::min({lo * p, lo * p_hi, hi * p, hi * p_hi});
        b = std::max({lo * p, lo * p_hi, hi * p, hi * p_hi});
        break;
      }
      case OpCode::kShr: {  // floor(x / 2^c), the same
        const i128 p = i128{1} << int(c), p_hi = i128{1} << int(c_hi);
        a = std::min(
            {floor_div(lo, p), floor_div(lo, p_hi), floor_div(hi, p), floor_div(hi, p_hi)});
        b = std::max(
            {floor_div(lo, p), floor_div(lo, p_hi), floor_div(hi, p), floor_div(hi, p_hi)});
        break;
      }
      default:
        return false;
    }
    if (!fits(a) || !fits(b)) return false;  // it may overflow
    step.in_lo = chain.out_lo;
    step.in_hi = chain.out_hi;
    chain.steps.push_back(step);
    chain.out_lo = int64_t(std::min(a, b));
    chain.out_hi = int64_t(std::max(a, b));
    solver_.chains_.push_back(std::move(chain));
    out = Abs{Abs::Kind::kOld, int(solver_.chains_.size() - 1), base.slot, {}, kAll};
    return true;
  }

  // The values of an operand: a term's range, or an old feature's through its chain; nullopt
  // for any other value.
  std::optional<std::pair<i128, i128>> value_range(const Abs& v) {
    if (v.kind == Abs::Kind::kTerm) return term_range(v.term);
    if (v.kind == Abs::Kind::kAlt) {  // the union of the alternatives' ranges
      std::optional<std::pair<i128, i128>> out;
      for (const Abs& alt : v.alts) {
        const auto r = value_range(alt);
        if (!r) return std::nullopt;
        out =
            out ? std::pair{std::min(out->first, r->first), std::max(out->second, r->second)} : *r;
      }
      return out;
    }
    if (v.kind != Abs::Kind::kOld) return std::nullopt;
    const CandidateSolver::Chain chain = chain_or_fresh(v);
    return std::pair<i128, i128>{chain.out_lo, chain.out_hi};
  }
  static bool is_const(const Abs& v) {
    return v.kind == Abs::Kind::kTerm && v.term.kind == Term::Kind::kConst;
  }
  static bool is_term(const Abs& v) { return v.kind == Abs::Kind::kTerm; }
  bool ranged(const Term& t) const {
    return t.kind == Term::Kind::kRanged ||
           (t.kind == Term::Kind::kExpr && solver_.exprs_[size_t(t.value)].ranged);
  }
  static OpCode mirrored(OpCode op) {
    switch (op) {
      case OpCode::kLt:
        return OpCode::kGt;
      case OpCode::kLe:
        return OpCode::kGe;
      case OpCode::kGt:
        return OpCode::kLt;
      case OpCode::kGe:
        return OpCode::kLe;
      default:
        return op;
    }
  }

  // One instruction; false when the body may fault (or its code is not understood).
  bool step(const Instr& in, size_t pc, std::vector<Abs>& stack,
            std::map<size_t, std::vector<Arrival>>& pending, bool& reachable) {
    auto pop = [&] {
      Abs v = stack.back();
      stack.pop_back();
      return v;
    };
    const auto is_jump = [&] {
      return in.op == OpCode::kJump || in.op == OpCode::kJumpIfFalsePop ||
             in.op == OpCode::kJumpIfFalseKeep || in.op == OpCode::kJumpIfTrueKeep;
    };
    if (is_jump() && (in.arg <= int64_t(pc) || size_t(in.arg) > program_.code.size()))
      return false;  // backward or out of range: not the code generator's
    const size_t target = size_t(in.arg);
    switch (in.op) {
      case OpCode::kConst:
        stack.push_back(
            Abs{Abs::Kind::kTerm, -1, 0, Term{Term::Kind::kConst, in.arg}, kAll, true, -1, pc});
        return true;
      case OpCode::kLoad:
        if (in.arg >= 0 && size_t(in.arg) < solver_.domains_.size() &&
            solver_.is_ranged(size_t(in.arg))) {
          stack.push_back(Abs{Abs::Kind::kTerm, -1, 0, Term{Term::Kind::kRanged, in.arg}, kAll});
        } else if (in.arg >= 0 && size_t(in.arg) < solver_.domains_.size() &&
                   !solver_.is_input(size_t(in.arg))) {
          stack.push_back(
              Abs{Abs::Kind::kOld, -1, size_t(in.arg), {}, kAll, true, int(in.arg), pc});
        } else {
          stack.push_back(Abs{Abs::Kind::kTerm, -1, 0, Term{Term::Kind::kSlot, in.arg}, kAll});
        }
        return true;
      case OpCode::kLoadHoisted:
        stack.push_back(Abs{Abs::Kind::kTerm, -1, 0, Term{Term::Kind::kHoisted, in.arg}, kAll});
        return true;
      case OpCode::kMapEnum:
      case OpCode::kNot:
      case OpCode::kBitNot:
      case OpCode::kPopcount:
      case OpCode::kLowestBit:
      case OpCode::kHighestBit: {  // never fault
        if (stack.empty()) return false;
        const auto fn = function(stack.back(), stack.back(), pc);
        stack.back() = fn ? *fn : Abs{};
        return true;
      }
      case OpCode::kNeg:
      case OpCode::kAbs: {  // fault only on INT64_MIN
        if (stack.empty()) return false;
        const Abs v = pop();
        Abs out;
        if (v.kind == Abs::Kind::kOld &&
            chain_or_fresh(v).out_lo > std::numeric_limits<int64_t>::min() &&
            extend(v, Step{in.op, Term{}}, out)) {  // kNeg: 0 - x
          stack.push_back(pure_as(out, v, v));
          return true;
        }
        const auto fn = function(v, v, pc);  // tabulated: it faults at no value
        if (!fn) return false;
        stack.push_back(*fn);
        return true;
      }
      case OpCode::kJump:
        if (stack.empty()) return false;
        pending[target].push_back(
            {stack, guarded(pc, truth(stack.back())), false, guarded(pc, kAll)});
        reachable = false;
        return true;
      case OpCode::kJumpIfFalsePop: {
        if (stack.empty()) return false;
        const Abs cond = pop();
        pending[target].push_back({stack, kAll, true, kAll, negation(cond)});
        guards_.push_back({pc, target, truth(cond)});
        return true;
      }
      case OpCode::kJumpIfFalseKeep:
        if (stack.empty()) return false;
        pending[target].push_back({stack, kNone, false});
        guards_.push_back({pc, target, truth(stack.back())});
        stack.pop_back();
        return true;
      case OpCode::kJumpIfTrueKeep:
        if (stack.empty()) return false;
        pending[target].push_back({stack, guarded(pc, truth(stack.back())), false});
        stack.pop_back();
        return true;
      default:
        break;
    }
    // Binary operations: a (below) op b (top).
    if (stack.size() < 2) return false;
    const Abs b = pop();
    const Abs a = pop();
    // A value of one old feature alone, tabulated (nullopt: not pure, too many values, or it
    // faults at some value).
    const auto tabulated = [&] { return function(a, b, pc); };
    switch (in.op) {
      case OpCode::kEq:
      case OpCode::kLt:
      case OpCode::kLe:
      case OpCode::kGt:
      case OpCode::kGe: {
        Abs out{Abs::Kind::kBool, -1, 0, {}, kAll};
        if (a.kind == Abs::Kind::kAlt || b.kind == Abs::Kind::kAlt) {
          // One of the alternatives compares so: the union of their comparisons.
          const std::vector<Abs> left = a.kind == Abs::Kind::kAlt ? a.alts : std::vector<Abs>{a};
          const std::vector<Abs> right = b.kind == Abs::Kind::kAlt ? b.alts : std::vector<Abs>{b};
          int node = kNone;
          for (const Abs& x : left)
            for (const Abs& y : right)
              node = disj(node, conj(conj(comparison(in.op, x, y), x.guard), y.guard));
          out.node = node == kNone ? kAll : node;
        } else if (a.kind == Abs::Kind::kOld && b.kind == Abs::Kind::kTerm) {
          out.node = add(Node{Node::Kind::kCompare, in.op, chain_of(a), b.term, -1, -1, {}});
          out.single = true;
        } else if (a.kind == Abs::Kind::kTerm && b.kind == Abs::Kind::kOld) {
          out.node =
              add(Node{Node::Kind::kCompare, mirrored(in.op), chain_of(b), a.term, -1, -1, {}});
          out.single = true;
        } else if (const auto fn = tabulated()) {
          out = *fn;  // a condition on one old feature alone
        } else if (is_term(a) && is_term(b)) {
          out.node = test(in.op, a.term, b.term);  // of given features
          out.single = out.node != kAll;
        }
        stack.push_back(pure_as(out, a, b));
        return true;
      }
      case OpCode::kNe: {
        const auto fn = tabulated();
        Abs out = fn ? *fn : Abs{Abs::Kind::kBool, -1, 0, {}, kAll};
        if (!fn && is_term(a) && is_term(b)) out.node = test(in.op, a.term, b.term);
        stack.push_back(out);
        return true;
      }
      case OpCode::kMin:  // min(x, t), max(x, t): a step where t's range is known
      case OpCode::kMax: {
        Abs out;
        if (a.kind == Abs::Kind::kOld && is_term(b) && extend(a, Step{in.op, b.term}, out)) {
          stack.push_back(pure_as(out, a, b));
        } else if (b.kind == Abs::Kind::kOld && is_term(a) && extend(b, Step{in.op, a.term}, out)) {
          stack.push_back(pure_as(out, a, b));
        } else {
          const auto fn = tabulated();
          stack.push_back(fn ? *fn : Abs{});  // never faults; otherwise bounds nothing
        }
        return true;
      }
      case OpCode::kBitAnd:
      case OpCode::kBitXor:
      case OpCode::kBitOr: {  // never fault
        Abs out;
        if (const auto fn = tabulated()) {
          out = *fn;
        } else if (in.op == OpCode::kBitXor) {  // x ^ t or t ^ x, by a term of known range
          const Abs& x = a.kind == Abs::Kind::kOld ? a : b;
          const Abs& t = a.kind == Abs::Kind::kOld ? b : a;
          if (x.kind == Abs::Kind::kOld && is_term(t) && extend(x, Step{in.op, t.term}, out))
            out = pure_as(out, a, b);
        }
        stack.push_back(out);
        return true;
      }
      case OpCode::kMod:  // faults only on a zero divisor
      case OpCode::kBit:  // faults only on an index outside 0..63
        if (const auto fn = tabulated()) {
          stack.push_back(*fn);
          return true;
        }
        if (Abs out; in.op == OpCode::kMod && a.kind == Abs::Kind::kOld && is_term(b) &&
                     extend(a, Step{in.op, b.term}, out)) {  // by a term that is never 0
          stack.push_back(pure_as(out, a, b));
          return true;
        }
        // Bounds nothing, but cannot fault when the divisor's or index's range is safe
        // (`old.b % (new.m + 1)` over more periods than a step keeps).
        if (const auto r = value_range(b); !r || !faults_nowhere(in.op, value_range(a), *r))
          return false;
        stack.push_back(Abs{});
        return true;
      case OpCode::kAdd:
      case OpCode::kSub:
      case OpCode::kMul:
      case OpCode::kDiv:
      case OpCode::kShl:
      case OpCode::kShr: {
        Abs out;
        if (arithmetic(in.op, a, b, out)) {
          stack.push_back(pure_as(out, a, b));
          return true;
        }
        // A value of ?: by a term: the step on each alternative, under its guard.
        if ((a.kind == Abs::Kind::kAlt && is_term(b)) ||
            (is_term(a) && b.kind == Abs::Kind::kAlt)) {
          const bool left = a.kind == Abs::Kind::kAlt;
          Abs alternatives{Abs::Kind::kAlt, -1, 0, {}, kAll};
          bool ok = true;
          for (const Abs& x : (left ? a : b).alts) {
            Abs step_out;
            ok = ok && arithmetic(in.op, left ? x : a, left ? b : x, step_out);
            step_out.guard = x.guard;
            alternatives.alts.push_back(std::move(step_out));
          }
          if (ok) {
            stack.push_back(std::move(alternatives));
            return true;
          }
        }
        // `old.d * old.d`, `(old.b ^ 1) + 2`, or a step that may overflow at some value: proved
        // fault-free by its tabulation, or by its operands' ranges (`new.b / (old.b + 1)` bounds
        // nothing, but the rest of the predicate may), or an operation we cannot prove
        // fault-free.
        if (const auto fn = tabulated()) {
          stack.push_back(*fn);
          return true;
        }
        // A square of one chain, `(old.b - new.b) * (old.b - new.b)`: a step, when it cannot
        // overflow over the chain's range.
        if (Step square{OpCode::kMul, Term{}, 0, 0, true};
            in.op == OpCode::kMul && same_value(a, b) && extend(a, square, out)) {
          stack.push_back(pure_as(out, a, b));
          return true;
        }
        if (const auto r = value_range(b); !r || !faults_nowhere(in.op, value_range(a), *r))
          return false;
        stack.push_back(Abs{});
        return true;
      }
      default:
        return false;
    }
  }

  // The free old feature that a and b (a below, b on top) are pure of together: both pure, of
  // one feature between them; -1 when not.
  static int pure_slot_of(const Abs& a, const Abs& b) {
    if (!a.pure || !b.pure) return -1;
    if (a.pure_slot >= 0 && b.pure_slot >= 0 && a.pure_slot != b.pure_slot) return -1;
    return std::max(a.pure_slot, b.pure_slot);
  }
  // `out`, the value of an instruction on operands a and b, marked pure when they are.
  static Abs pure_as(Abs out, const Abs& a, const Abs& b) {
    const int slot = pure_slot_of(a, b);
    if (slot >= 0) out.pure = true, out.pure_slot = slot, out.from = a.from;
    return out;
  }

  // The value of the instruction at pc on pure operands a and b (a == b for a unary one), as a
  // function of their old feature tabulated over its domain: kOld through a chain that starts
  // from the function's value (its index), or for a comparison (or !) kBool whose truth is where
  // the function is 1. nullopt when the operands are not pure of one feature, the functions of
  // this predicate would tabulate more than kMaxIndexedValues values, or the code faults at one.
  std::optional<Abs> function(const Abs& a, const Abs& b, size_t pc) {
    const int slot = pure_slot_of(a, b);
    if (slot < 0) return std::nullopt;
    const CandidateSolver::Range domain = solver_.domains_[size_t(slot)];
    const i128 count = i128{domain.second} - domain.first + 1;
    if (count > i128{CandidateSolver::kMaxIndexedValues - tabulated_}) return std::nullopt;
    tabulated_ += uint64_t(count);
    Program code;
    code.code.assign(program_.code.begin() + std::ptrdiff_t(a.from),
                     program_.code.begin() + std::ptrdiff_t(pc + 1));
    code.tables = program_.tables;
    code.max_stack = program_.max_stack;
    code.hoisted_base = program_.hoisted_base;
    std::vector<int64_t> slots(program_.slot_count(), 0), values;
    values.reserve(size_t(domain.second - domain.first) + 1);
    try {
      for (int64_t v = domain.first;; ++v) {
        slots[size_t(slot)] = v;
        values.push_back(code.run(slots.data(), nullptr));
        if (v == domain.second) break;
      }
    } catch (const EvalFault&) {
      return std::nullopt;
    }
    CandidateSolver::Index index = index_of(values, domain.first);
    CandidateSolver::Chain chain;
    chain.slot = size_t(slot);
    chain.index = int(solver_.indexes_.size());
    chain.out_lo = index.keys.front();
    chain.out_hi = index.keys.back();
    solver_.indexes_.push_back(std::move(index));
    solver_.chains_.push_back(std::move(chain));
    Abs out{Abs::Kind::kOld, int(solver_.chains_.size() - 1), size_t(slot), {}, kAll, true, slot,
            a.from};
    const OpCode op = program_.code[pc].op;
    const bool boolean = op == OpCode::kEq || op == OpCode::kNe || op == OpCode::kLt ||
                         op == OpCode::kLe || op == OpCode::kGt || op == OpCode::kGe ||
                         op == OpCode::kNot;
    if (boolean) {
      out.kind = Abs::Kind::kBool;
      out.node = add(Node{
          Node::Kind::kCompare, OpCode::kEq, out.chain, Term{Term::Kind::kConst, 1}, -1, -1, {}});
    }
    return out;
  }

  // The term a op b (kAdd, kSub, kMul); false when a value of a and b in their ranges overflows
  // it (or a range is unknown: a hoisted term's).
  bool combine(OpCode op, const Term& a, const Term& b, Abs& out) {
    const auto ra = term_range(a), rb = term_range(b);
    if (!ra || !rb) return false;
    i128 lo = 0, hi = 0;
    if (op == OpCode::kMul && same_term(a, b)) {  // a square: 0 between negative and positive
      lo = ra->first <= 0 && ra->second >= 0
               ? 0
               : std::min(ra->first * ra->first, ra->second * ra->second);
      hi = std::max(ra->first * ra->first, ra->second * ra->second);
    } else if (op == OpCode::kMul) {
      const i128 corners[4] = {ra->first * rb->first, ra->first * rb->second,
                               ra->second * rb->first, ra->second * rb->second};
      lo = *std::min_element(corners, corners + 4);
      hi = *std::max_element(corners, corners + 4);
    } else if (op == OpCode::kAdd) {
      lo = ra->first + rb->first, hi = ra->second + rb->second;
    } else {
      lo = ra->first - rb->second, hi = ra->second - rb->first;
    }
    if (!fits(lo) || !fits(hi)) return false;
    solver_.exprs_.push_back(
        CandidateSolver::Expr{op, a, b, int64_t(lo), int64_t(hi), ranged(a) || ranged(b)});
    out = Abs{Abs::Kind::kTerm, -1, 0, Term{Term::Kind::kExpr, int64_t(solver_.exprs_.size() - 1)},
              kAll};
    return true;
  }

  // The chain of an old-feature value: its own, or the empty chain over the feature's domain.
  CandidateSolver::Chain chain_or_fresh(const Abs& v) const {
    if (v.chain >= 0) return solver_.chains_[size_t(v.chain)];
    CandidateSolver::Chain chain;
    chain.slot = v.slot;
    chain.out_lo = solver_.domains_[v.slot].first;
    chain.out_hi = solver_.domains_[v.slot].second;
    return chain;
  }

  // a op b (kAdd, kSub, kMul, kDiv, kShl, kShr) as a step on an old value by a term, or as an
  // expression of given features; false when it is neither (or may fault or overflow).
  bool arithmetic(OpCode op, const Abs& a, const Abs& b, Abs& out) {
    const bool additive = op == OpCode::kAdd || op == OpCode::kSub;
    if (a.kind == Abs::Kind::kOld && is_term(b))
      return extend(a, Step{op, b.term}, out);  // x op c, and x op t
    if (b.kind == Abs::Kind::kOld && is_term(a) && (additive || op == OpCode::kMul))
      // t + x, t * x; t - x is the chain's kNeg step by t.
      return extend(b, Step{op == OpCode::kSub ? OpCode::kNeg : op, a.term}, out);
    if (is_term(a) && is_term(b) && solver_.free_slot_ && (additive || op == OpCode::kMul))
      return combine(op, a.term, b.term, out);  // of given features
    return false;
  }
  // Where the condition fails (a superset), when it is one comparison or a term: the flipped
  // comparison, whose node is a superset of where it holds as any is; else every value.
  int negation(const Abs& cond) {
    if (cond.kind == Abs::Kind::kTerm) return test(OpCode::kEq, cond.term, Term{});
    if (cond.kind != Abs::Kind::kBool || !cond.single || cond.node < 0) return kAll;
    const Node node = solver_.nodes_[size_t(cond.node)];
    const auto flipped = [](OpCode op) {
      switch (op) {
        case OpCode::kEq:
          return OpCode::kNe;
        case OpCode::kNe:
          return OpCode::kEq;
        case OpCode::kLt:
          return OpCode::kGe;
        case OpCode::kLe:
          return OpCode::kGt;
        case OpCode::kGt:
          return OpCode::kLe;
        default:  // kGe
          return OpCode::kLt;
      }
    };
    if (node.kind == Node::Kind::kTest) return test(flipped(node.compare), node.term, node.other);
    if (node.kind != Node::Kind::kCompare) return kAll;
    const auto compare = [&](OpCode op) {
      return add(Node{Node::Kind::kCompare, op, node.chain, node.term, -1, -1, {}});
    };
    if (node.compare == OpCode::kEq) return disj(compare(OpCode::kLt), compare(OpCode::kGt));
    return compare(flipped(node.compare));
  }
  // The node of `x op y` for values of old features and terms: a comparison of the old one,
  // a test of two terms, or every value.
  int comparison(OpCode op, const Abs& x, const Abs& y) {
    if (x.kind == Abs::Kind::kOld && y.kind == Abs::Kind::kTerm)
      return add(Node{Node::Kind::kCompare, op, chain_of(x), y.term, -1, -1, {}});
    if (x.kind == Abs::Kind::kTerm && y.kind == Abs::Kind::kOld)
      return add(Node{Node::Kind::kCompare, mirrored(op), chain_of(y), x.term, -1, -1, {}});
    if (x.kind == Abs::Kind::kTerm && y.kind == Abs::Kind::kTerm) return test(op, x.term, y.term);
    return kAll;
  }
  // Whether two terms are one value: equal, or expressions of equal terms (`old.b - new.y`
  // computed twice, with b given or ranged).
  bool same_term(const Term& a, const Term& b) const {
    if (a.kind != b.kind) return false;
    if (a.kind != Term::Kind::kExpr) return a.value == b.value;
    const CandidateSolver::Expr& x = solver_.exprs_[size_t(a.value)];
    const CandidateSolver::Expr& y = solver_.exprs_[size_t(b.value)];
    return x.op == y.op && same_term(x.a, y.a) && same_term(x.b, y.b);
  }
  // Whether a and b are the same value of an old feature: one feature through equal chains.
  bool same_value(const Abs& a, const Abs& b) const {
    if (a.kind != Abs::Kind::kOld || b.kind != Abs::Kind::kOld || a.slot != b.slot) return false;
    const CandidateSolver::Chain x = chain_or_fresh(a), y = chain_or_fresh(b);
    return x.index == y.index && x.steps == y.steps;
  }

  // The chain index of an old-feature value, adding the empty chain on first use.
  int chain_of(const Abs& v) {
    if (v.chain >= 0) return v.chain;
    solver_.chains_.push_back(chain_or_fresh(v));
    return int(solver_.chains_.size() - 1);
  }

  const Program& program_;
  CandidateSolver solver_;
  std::vector<Guard> guards_;
  // hoisted_range() of each subexpression, once asked; the runs it took, at most kMaxHoistedRuns.
  std::vector<std::optional<std::optional<std::pair<i128, i128>>>> hoisted_ranges_;
  uint64_t hoisted_runs_ = 0;
  uint64_t tabulated_ = 0;  // the values of the functions tabulated, at most kMaxIndexedValues
};

std::optional<CandidateSolver> CandidateSolver::make(const Program& program,
                                                     std::span<const Range> domains,
                                                     std::span<const Range> new_domains,
                                                     std::optional<size_t> free_slot,
                                                     std::span<const size_t> ranged) {
  if (domains.empty() || (free_slot && *free_slot >= domains.size())) return std::nullopt;
  for (const size_t slot : ranged)
    if (!free_slot || slot >= domains.size() || slot == *free_slot) return std::nullopt;
  for (const Range& d : domains)
    if (d.first > d.second) return std::nullopt;
  for (const Range& d : new_domains)
    if (d.first > d.second) return std::nullopt;
  std::optional<CandidateSolver> solver =
      SolverBuilder(program, domains, new_domains, free_slot, ranged).build();
  if (solver) solver->fix_nodes();
  return solver;
}

bool CandidateSolver::term_reads_slots(const Term& term) const {
  switch (term.kind) {
    case Term::Kind::kConst:
    case Term::Kind::kRanged:
      return false;
    case Term::Kind::kExpr:
      return !exprs_[size_t(term.value)].ranged;
    default:
      return true;
  }
}

bool CandidateSolver::reads_slots(int index) const {
  const Node& node = nodes_[size_t(index)];
  switch (node.kind) {
    case Node::Kind::kCompare: {
      if (term_reads_slots(node.term)) return true;
      for (const Step& step : chains_[size_t(node.chain)].steps)
        if (term_reads_slots(step.by)) return true;
      return false;
    }
    case Node::Kind::kAnd:
    case Node::Kind::kOr:
      return reads_slots(node.a) || reads_slots(node.b);
    default:
      return true;
  }
}

// Children come before their parents in nodes_, so each fixed node is made from its fixed
// children's boxes (a node not made yet is evaluated as before).
void CandidateSolver::fix_nodes() {
  fixed_.assign(nodes_.size(), std::nullopt);
  for (size_t k = 0; k < nodes_.size(); ++k) {
    if (reads_slots(int(k))) continue;
    Fixed f;
    f.ok = eval(int(k), nullptr, f.boxes);
    if (f.ok && domains_.size() == 1) disjoint_ranges(f.boxes);
    fixed_[k] = std::move(f);
  }
}

bool CandidateSolver::side(int node, const int64_t* slots, WideBoxes& own,
                           const WideBoxes*& boxes) const {
  if (size_t(node) < fixed_.size() && fixed_[size_t(node)]) {
    boxes = &fixed_[size_t(node)]->boxes;
    return fixed_[size_t(node)]->ok;
  }
  boxes = &own;
  return eval(node, slots, own);
}

int64_t CandidateSolver::term_value(const Term& term, const int64_t* slots) const {
  switch (term.kind) {
    case Term::Kind::kConst:
      return term.value;
    case Term::Kind::kSlot:
      return slots[term.value];
    case Term::Kind::kExpr: {  // in range by construction: no overflow in int64
      const Expr& e = exprs_[size_t(term.value)];
      const int64_t a = term_value(e.a, slots), b = term_value(e.b, slots);
      return e.op == OpCode::kMul ? a * b : e.op == OpCode::kAdd ? a + b : a - b;
    }
    case Term::Kind::kHoisted:
    case Term::Kind::kRanged:  // never asked: term_interval() gives its range
      break;
  }
  return slots[hoisted_base_ + size_t(term.value)];
}

// Inlined: eval() asks it at every comparison and step, once per projection or more.
[[gnu::always_inline]] inline std::pair<i128, i128> CandidateSolver::term_interval(
    const Term& term, const int64_t* slots) const {
  if (term.kind == Term::Kind::kConst) return {term.value, term.value};
  if (term.kind == Term::Kind::kSlot) return {slots[term.value], slots[term.value]};
  if (term.kind == Term::Kind::kRanged) {
    const Range& d = domains_[size_t(term.value)];
    return {d.first, d.second};
  }
  if (term.kind == Term::Kind::kExpr && exprs_[size_t(term.value)].ranged) {
    const Expr& e = exprs_[size_t(term.value)];
    return {e.lo, e.hi};
  }
  const i128 v = term_value(term, slots);
  return {v, v};
}

bool CandidateSolver::eval(int index, const int64_t* slots, WideBoxes& out) const {
  if (size_t(index) < fixed_.size() && fixed_[size_t(index)]) {
    out = fixed_[size_t(index)]->boxes;
    return fixed_[size_t(index)]->ok;
  }
  const Node& node = nodes_[size_t(index)];
  if (node.kind == Node::Kind::kTest) {
    const int64_t a = term_value(node.term, slots), b = term_value(node.other, slots);
    bool holds = false;
    switch (node.compare) {
      case OpCode::kEq:
        holds = a == b;
        break;
      case OpCode::kNe:
        holds = a != b;
        break;
      case OpCode::kLt:
        holds = a < b;
        break;
      case OpCode::kLe:
        holds = a <= b;
        break;
      case OpCode::kGt:
        holds = a > b;
        break;
      default:  // kGe
        holds = a >= b;
        break;
    }
    if (holds) out.push_back(whole());
    return true;
  }
  if (node.kind == Node::Kind::kAnd || node.kind == Node::Kind::kOr) {
    // Never kAll or kNone: conj() and disj() fold those. A fixed side is read in place.
    WideBoxes own_a, own_b;
    const WideBoxes* a = nullptr;
    const WideBoxes* b = nullptr;
    if (!side(node.a, slots, own_a, a)) return false;
    if (a->empty() && node.kind == Node::Kind::kAnd) return true;  // a test that fails
    // A test that holds: the whole domain, which && leaves the other side and || takes.
    const auto is_whole = [&](const WideBoxes& boxes) {
      return boxes.size() == 1 && boxes[0] == whole();
    };
    const auto take = [&](const WideBoxes* boxes) {  // moved when it is this call's own
      if (boxes == &own_a) {
        out = std::move(own_a);
      } else if (boxes == &own_b) {
        out = std::move(own_b);
      } else {
        out = *boxes;
      }
    };
    if (node.kind == Node::Kind::kOr && is_whole(*a)) {
      take(a);
      return true;
    }
    if (!side(node.b, slots, own_b, b)) return false;
    if (node.kind == Node::Kind::kAnd && (is_whole(*a) || is_whole(*b))) {
      take(is_whole(*a) ? b : a);
      return true;
    }
    if (node.kind == Node::Kind::kOr) {
      take(a);
      out.insert(out.end(), b->begin(), b->end());
    } else if (domains_.size() == 1) {  // ranges, sorted and disjoint (a fixed side is)
      if (a == &own_a) disjoint_ranges(own_a);
      if (b == &own_b) disjoint_ranges(own_b);
      if (a->size() > b->size()) std::swap(a, b);
      if (8 * a->size() < b->size()) {
        // Few against many (a window against every other value): each of the few finds its
        // first overlap among the many by bisection.
        for (const WideBox& x : *a) {
          auto y = std::partition_point(b->begin(), b->end(),
                                        [&](const WideBox& r) { return r[0].second < x[0].first; });
          for (; y != b->end() && (*y)[0].first <= x[0].second; ++y)
            out.push_back(WideBox{
                {std::max(x[0].first, (*y)[0].first), std::min(x[0].second, (*y)[0].second)}});
        }
        return out.size() <= box_limit();
      }
      for (size_t i = 0, j = 0; i < a->size() && j < b->size();) {  // a sweep over both
        const auto& x = (*a)[i][0];
        const auto& y = (*b)[j][0];
        const i128 lo = std::max(x.first, y.first), hi = std::min(x.second, y.second);
        if (lo <= hi) out.push_back(WideBox{{lo, hi}});
        if (x.second < y.second) {
          ++i;
        } else {
          ++j;
        }
      }
    } else {
      for (const WideBox& x : *a)
        for (const WideBox& y : *b) {
          WideBox box(x.size());
          bool empty = false;
          for (size_t k = 0; k < x.size(); ++k) {
            box[k] = {std::max(x[k].first, y[k].first), std::min(x[k].second, y[k].second)};
            empty = empty || box[k].first > box[k].second;
          }
          if (!empty) out.push_back(std::move(box));
        }
    }
    return out.size() <= box_limit();
  }
  // chain(x) OP t: the range of the chain's value, then its preimage step by step.
  // A ranged term: the chain's values that compare so with some value of its range.
  const Chain& chain = chains_[size_t(node.chain)];
  const auto [t_lo, t_hi] = term_interval(node.term, slots);
  i128 range_lo = chain.out_lo, range_hi = chain.out_hi;
  switch (node.compare) {
    case OpCode::kEq:
      range_lo = std::max(range_lo, t_lo), range_hi = std::min(range_hi, t_hi);
      break;
    case OpCode::kLt:
      range_hi = std::min(range_hi, t_hi - 1);
      break;
    case OpCode::kLe:
      range_hi = std::min(range_hi, t_hi);
      break;
    case OpCode::kGt:
      range_lo = std::max(range_lo, t_lo + 1);
      break;
    default:  // kGe
      range_lo = std::max(range_lo, t_lo);
      break;
  }
  // The preimage step by step: a range per step, two through abs.
  WideRanges ranges = {{range_lo, range_hi}}, next;
  for (size_t k = chain.steps.size(); k-- > 0 && !ranges.empty();) {
    const Step& s = chain.steps[k];
    const auto [c, c_hi] = term_interval(s.by, slots);  // c == c_hi unless + - by a ranged term
    next.clear();
    for (const auto& [out_lo, out_hi] : ranges) {
      if (out_lo > out_hi) continue;
      const i128 lo = out_lo, hi = out_hi;
      i128 a = lo, b = hi;  // the input range whose output may lie in [lo, hi]
      switch (s.op) {
        case OpCode::kAdd:
          a = lo - c_hi, b = hi - c;
          break;
        case OpCode::kSub:
          a = lo + c, b = hi + c_hi;
          break;
        case OpCode::kNeg:  // c - x
          a = c - hi, b = c_hi - lo;
          break;
        case OpCode::kAbs: {  // |x| in [lo, hi]: x in [-hi, -lo'] or [lo', hi], lo' = max(lo, 0)
          const i128 low = std::max(lo, i128{0});
          if (low > hi) continue;
          next.emplace_back(std::max(-hi, i128{s.in_lo}), std::min(-low, i128{s.in_hi}));
          a = low, b = hi;
          break;
        }
        case OpCode::kMin:  // min(x, c): x itself below c, c from c on
          if (c >= lo && c <= hi) next.emplace_back(std::max(c, i128{s.in_lo}), i128{s.in_hi});
          a = lo, b = std::min(hi, c - 1);
          break;
        case OpCode::kMax:  // max(x, c): x itself above c, c up to c
          if (c >= lo && c <= hi) next.emplace_back(i128{s.in_lo}, std::min(c, i128{s.in_hi}));
          a = std::max(lo, c + 1), b = hi;
          break;
        case OpCode::kMul:
          if (s.square) {  // x * x in [lo, hi]: |x| in [r_lo, r_hi], two ranges as for abs
            const i128 low = std::max(lo, i128{0});
            const i128 high = std::min(hi, i128{std::numeric_limits<int64_t>::max()});
            if (low > high) continue;
            const i128 r_lo = ceil_sqrt(low), r_hi = floor_sqrt(high);
            if (r_lo > r_hi) continue;
            next.emplace_back(std::max(-r_hi, i128{s.in_lo}), std::min(-r_lo, i128{s.in_hi}));
            a = r_lo, b = r_hi;
          } else if (c == 0) {  // every x gives 0
            if (lo > 0 || hi < 0) continue;
            a = s.in_lo, b = s.in_hi;
          } else if (c > 0) {
            a = ceil_div(lo, c), b = floor_div(hi, c);
          } else {
            a = ceil_div(hi, c), b = floor_div(lo, c);
          }
          break;
        case OpCode::kDiv: {  // truncation: x / c == q for x within |c| - 1 of q * c
          const i128 m = c < 0 ? -c : c;
          a = std::min(lo * c, hi * c) - (m - 1), b = std::max(lo * c, hi * c) + (m - 1);
          break;
        }
        case OpCode::kShl: {
          const i128 p = i128{1} << int(c);
          a = ceil_div(lo, p), b = floor_div(hi, p);
          break;
        }
        case OpCode::kMod:  // x = q * |c| + r, r with x's sign: one run per period q
          mod_preimage(lo, hi, c < 0 ? -c : c, s.in_lo, s.in_hi, next);
          continue;
        case OpCode::kBitXor:
          xor_preimage(lo, hi, int64_t(c), next);  // clipped to the input below
          continue;
        default: {  // kShr: floor(x / 2^c)
          const i128 p = i128{1} << int(c);
          a = lo * p, b = hi * p + (p - 1);
          break;
        }
      }
      next.emplace_back(std::max(a, i128{s.in_lo}), std::min(b, i128{s.in_hi}));
    }
    if (s.op == OpCode::kBitXor)  // its blocks may reach outside the step's input
      for (auto& [from, to] : next)
        from = std::max(from, i128{s.in_lo}), to = std::min(to, i128{s.in_hi});
    if (next.size() > kMaxRuns) return false;
    std::swap(ranges, next);
  }
  if (chain.index >= 0) return from_index(indexes_[size_t(chain.index)], chain.slot, ranges, out);
  const Range& domain = domains_[chain.slot];
  for (const auto& [from, to] : ranges) {
    const i128 first = std::max(from, i128{domain.first}), last = std::min(to, i128{domain.second});
    if (first > last) continue;
    WideBox box = whole();
    box[chain.slot] = {first, last};
    out.push_back(std::move(box));
  }
  return out.size() <= box_limit();
}

bool CandidateSolver::from_index(const Index& index, size_t slot, const WideRanges& results,
                                 WideBoxes& out) const {
  // The runs of the groups whose result is in one of the ranges, merged where they touch (a
  // monotone function's consecutive results are consecutive runs).
  static thread_local std::vector<std::pair<uint32_t, uint32_t>> runs;  // per thread, reused
  runs.clear();
  for (const auto& [lo, hi] : results) {
    if (lo > hi) continue;
    const auto key_lo = std::lower_bound(index.keys.begin(), index.keys.end(), lo,
                                         [](int64_t key, i128 v) { return key < v; });
    const auto key_hi = std::upper_bound(index.keys.begin(), index.keys.end(), hi,
                                         [](i128 v, int64_t key) { return v < key; });
    const uint32_t begin = index.group_begin[size_t(key_lo - index.keys.begin())];
    const uint32_t end = index.group_begin[size_t(key_hi - index.keys.begin())];
    if (end - begin > kMaxRuns - runs.size()) return false;
    runs.insert(runs.end(), index.runs.begin() + begin, index.runs.begin() + end);
  }
  std::sort(runs.begin(), runs.end());
  for (size_t k = 0; k < runs.size();) {
    uint32_t last = runs[k].second;
    size_t next = k + 1;
    for (; next < runs.size() && runs[next].first <= last + 1; ++next)
      last = std::max(last, runs[next].second);
    if (out.size() == box_limit()) return false;
    WideBox box = whole();
    box[slot] = {i128{index.first} + runs[k].first, i128{index.first} + last};
    out.push_back(std::move(box));
    k = next;
  }
  return true;
}

bool CandidateSolver::bounds_every_feature() const {
  // The old slots that every box of node k bounds: a comparison's; both sides' under &&; those
  // of both sides under ||.
  const auto bounded = [&](const auto& self, int k) -> std::vector<bool> {
    const Node& node = nodes_[size_t(k)];
    std::vector<bool> out(domains_.size(), false);
    if (node.kind == Node::Kind::kCompare) {
      out[chains_[size_t(node.chain)].slot] = true;
    } else if (node.kind == Node::Kind::kAnd || node.kind == Node::Kind::kOr) {
      const std::vector<bool> a = self(self, node.a), b = self(self, node.b);
      for (size_t i = 0; i < out.size(); ++i)
        out[i] = node.kind == Node::Kind::kAnd ? a[i] || b[i] : a[i] && b[i];
    }
    return out;
  };
  const std::vector<bool> slots = bounded(bounded, root_);
  for (size_t i = 0; i < slots.size(); ++i)
    if (!slots[i] && !is_input(i) && !is_ranged(i)) return false;
  return true;
}

bool CandidateSolver::candidates(const int64_t* slots, std::vector<Box>& out) const {
  out.clear();
  static thread_local WideBoxes boxes;  // per thread, reused
  boxes.clear();
  if (!eval(root_, slots, boxes)) return false;
  if (domains_.size() == 1) {  // one feature: ranges sorted and merged, so the set is ascending
    std::sort(boxes.begin(), boxes.end());
    for (const WideBox& box : boxes) {
      if (!out.empty() && box[0].first <= i128{out.back()[0].second} + 1) {
        out.back()[0].second = std::max(out.back()[0].second, int64_t(box[0].second));
      } else {
        out.push_back(Box{{int64_t(box[0].first), int64_t(box[0].second)}});
      }
    }
    return true;
  }
  for (const WideBox& box : boxes) {
    Box narrow;
    for (const auto& [lo, hi] : box) narrow.emplace_back(int64_t(lo), int64_t(hi));
    for (size_t k = 0; k < narrow.size(); ++k)
      if (is_input(k)) narrow[k] = {slots[k], slots[k]};  // nothing bounds them
    out.push_back(std::move(narrow));
  }
  return true;
}

}  // namespace qmigrate::detail
