// The stack machine that runs compiled predicates (predicate.h): Program::prepare evaluates the
// hoisted subexpressions once per combination of new values, Program::run the body per old
// tuple. Iterative: the depth of an expression never reaches the native stack here.
#include <algorithm>
#include <bit>
#include <cassert>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "relation/predicate.h"

namespace qmigrate::detail {
namespace {

[[noreturn]] void fault(const Instr& in, std::string message) {
  throw EvalFault{in.column, std::move(message)};
}

std::string binary_text(int64_t a, std::string_view op, int64_t b) {
  return std::to_string(a) + " " + std::string(op) + " " + std::to_string(b);
}

}  // namespace

void Program::prepare(int64_t* slots, std::optional<HoistFaults>& faults) const {
  faults.reset();
  for (size_t i = 0; i < hoisted.size(); ++i) {
    try {
      slots[hoisted_base + i] = hoisted[i].run(slots, nullptr);
    } catch (const EvalFault& fault) {
      // Raised only if the body reaches this value: it may be short-circuited away.
      if (!faults) faults.emplace().faults.resize(hoisted.size());
      faults->faults[i] = fault;
      slots[hoisted_base + i] = 0;
    }
  }
}

int64_t Program::run_all(int64_t* slots) const {
  std::optional<HoistFaults> faults;
  prepare(slots, faults);
  return run(slots, faults ? &*faults : nullptr);
}

int64_t Program::run(const int64_t* slots, const HoistFaults* faults) const {
  constexpr size_t kInlineStack = 64;
  // Not zeroed: this is the hot loop. Every slot is written before it is read (the compiler
  // checked max_stack), which GCC's -Wmaybe-uninitialized cannot see through the VM.
#if defined(__GNUC__) && !defined(__clang__)  // clang has no such warning
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
  int64_t inline_stack[kInlineStack];
  std::vector<int64_t> heap_stack;
  int64_t* stack = inline_stack;
  if (max_stack > kInlineStack) {
    heap_stack.resize(max_stack);
    stack = heap_stack.data();
  }
  int64_t* sp = stack;  // one past the top
  const Instr* const begin = code.data();
  const Instr* const end = begin + code.size();
  constexpr int64_t kMin = std::numeric_limits<int64_t>::min();
  for (const Instr* pc = begin; pc != end; ++pc) {
    switch (pc->op) {
      case OpCode::kConst:
        *sp++ = pc->arg;
        break;
      case OpCode::kLoad:
        *sp++ = slots[pc->arg];
        break;
      case OpCode::kLoadHoisted:
        if (faults && faults->faults[size_t(pc->arg)]) throw *faults->faults[size_t(pc->arg)];
        *sp++ = slots[hoisted_base + size_t(pc->arg)];
        break;
      case OpCode::kMapEnum:
        sp[-1] = tables[size_t(pc->arg)][size_t(sp[-1])];
        break;
      case OpCode::kNeg:
        if (sp[-1] == kMin) fault(*pc, "integer overflow in -(" + std::to_string(kMin) + ")");
        sp[-1] = -sp[-1];
        break;
      case OpCode::kNot:
        sp[-1] = !sp[-1];
        break;
      case OpCode::kBitNot:
        sp[-1] = ~sp[-1];
        break;
      case OpCode::kAbs:
        if (sp[-1] == kMin) fault(*pc, "integer overflow in abs(" + std::to_string(kMin) + ")");
        sp[-1] = sp[-1] < 0 ? -sp[-1] : sp[-1];
        break;
      case OpCode::kPopcount:
        sp[-1] = std::popcount(static_cast<uint64_t>(sp[-1]));
        break;
      case OpCode::kLowestBit:
        sp[-1] = sp[-1] == 0 ? 0 : std::countr_zero(static_cast<uint64_t>(sp[-1])) + 1;
        break;
      case OpCode::kHighestBit:
        sp[-1] = 64 - std::countl_zero(static_cast<uint64_t>(sp[-1]));
        break;
      case OpCode::kJump:
        pc = begin + pc->arg - 1;
        break;
      case OpCode::kJumpIfFalsePop:
        if (*--sp == 0) pc = begin + pc->arg - 1;
        break;
      case OpCode::kJumpIfFalseKeep:
        if (sp[-1] == 0) {
          pc = begin + pc->arg - 1;
        } else {
          --sp;
        }
        break;
      case OpCode::kJumpIfTrueKeep:
        if (sp[-1] != 0) {
          pc = begin + pc->arg - 1;
        } else {
          --sp;
        }
        break;
      default: {
        // Binary operations: a (below) op b (top).
        const int64_t b = *--sp;
        const int64_t a = sp[-1];
        int64_t r = 0;
        switch (pc->op) {
          case OpCode::kMul:
            if (__builtin_mul_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "*", b));
            break;
          case OpCode::kAdd:
            if (__builtin_add_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "+", b));
            break;
          case OpCode::kSub:
            if (__builtin_sub_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "-", b));
            break;
          case OpCode::kDiv:
            if (b == 0) fault(*pc, "division by zero in " + binary_text(a, "/", b));
            if (a == kMin && b == -1) fault(*pc, "integer overflow in " + binary_text(a, "/", b));
            r = a / b;
            break;
          case OpCode::kMod:
            if (b == 0) fault(*pc, "modulo by zero in " + binary_text(a, "%", b));
            r = (b == -1) ? 0 : a % b;  // INT64_MIN % -1 is 0 (and UB in C++)
            break;
          case OpCode::kShl:
            if (b < 0 || b > 63)
              fault(*pc, "shift count outside 0..63 in " + binary_text(a, "<<", b));
            r = static_cast<int64_t>(static_cast<uint64_t>(a) << b);
            if ((r >> b) != a) fault(*pc, "integer overflow in " + binary_text(a, "<<", b));
            break;
          case OpCode::kShr:
            if (b < 0 || b > 63)
              fault(*pc, "shift count outside 0..63 in " + binary_text(a, ">>", b));
            r = a >> b;
            break;
          case OpCode::kBit:
            if (b < 0 || b > 63) {
              fault(*pc, "bit index outside 0..63 in bit(" + std::to_string(a) + ", " +
                             std::to_string(b) + ")");
            }
            r = (a >> b) & 1;
            break;
          case OpCode::kMin:
            r = std::min(a, b);
            break;
          case OpCode::kMax:
            r = std::max(a, b);
            break;
          case OpCode::kLt:
            r = a < b;
            break;
          case OpCode::kLe:
            r = a <= b;
            break;
          case OpCode::kGt:
            r = a > b;
            break;
          case OpCode::kGe:
            r = a >= b;
            break;
          case OpCode::kEq:
            r = a == b;
            break;
          case OpCode::kNe:
            r = a != b;
            break;
          case OpCode::kBitAnd:
            r = a & b;
            break;
          case OpCode::kBitXor:
            r = a ^ b;
            break;
          case OpCode::kBitOr:
            r = a | b;
            break;
          default:
            assert(false && "unknown opcode");
        }
        sp[-1] = r;
      }
    }
  }
  assert(sp == stack + 1);
  return stack[0];
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
}

}  // namespace qmigrate::detail
