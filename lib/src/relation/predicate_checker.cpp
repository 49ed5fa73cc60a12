// Predicate compiler, stage 3: resolves old.X/new.X against the scope and checks the types
// (the typing rules of docs/reference.md: booleans for && || ! and conditions, integers for
// arithmetic, enums compared only with == and != against values of their domain).
#include <algorithm>
#include <cassert>
#include <string>
#include <vector>

#include "relation/predicate_stages.h"

namespace qmigrate::detail {
namespace {

std::string domain_text(const Feature& f) {
  std::string out;
  for (size_t i = 0; i < f.values.size(); ++i) {
    if (i) out += ", ";
    out += f.values[i];
  }
  return out;
}

class Checker {
 public:
  Checker(std::string_view text, const PredicateScope& scope) : text_(text), scope_(scope) {}

  CheckedNames run(Node& root) {
    check(root);
    CheckedNames out;
    std::sort(new_read_.begin(), new_read_.end());
    new_read_.erase(std::unique(new_read_.begin(), new_read_.end()), new_read_.end());
    std::sort(old_read_.begin(), old_read_.end());
    old_read_.erase(std::unique(old_read_.begin(), old_read_.end()), old_read_.end());
    out.new_read = std::move(new_read_);
    out.old_read = std::move(old_read_);
    return out;
  }

 private:
  [[noreturn]] void fail(size_t offset, std::string message) const {
    fail_at(text_, offset, std::move(message));
  }
  const Feature& feature_of(const Node& ref) const { return referenced_feature(ref, scope_); }

  static std::string operand_name(const Node& n, std::string_view fallback) {
    switch (n.kind) {
      case Node::Kind::kRef:
        return std::string(n.is_old ? "old." : "new.") + n.text;
      case Node::Kind::kEnumLit:
        return "'" + n.text + "'";
      default:
        return std::string(fallback);
    }
  }

  void need(const Node& operand, ValueType want, const std::string& what,
            std::string_view fallback) {
    if (operand.type == want) return;
    std::string msg = what + " needs " + (want == ValueType::kInt ? "integers" : "booleans") +
                      ", but " + operand_name(operand, fallback) + " is " +
                      type_phrase(operand.type);
    if (operand.type == ValueType::kEnum) msg += "; enums compare only with '==' and '!='";
    fail(operand.start, msg);
  }

  void resolve(Node& n) {
    if (n.is_old) {
      for (size_t i = 0; i < scope_.old_features.size(); ++i) {
        if (scope_.old_features[i].name == n.text) {
          n.feature = i;
          old_read_.push_back(i);
          return;
        }
      }
      std::string other = scope_.other_rule_of ? scope_.other_rule_of(n.text) : std::string();
      if (!other.empty()) {
        fail(n.start, "old." + n.text + " belongs to another rule (" + other +
                          "); a rule reads only its own old features");
      }
      fail(n.start, "unknown feature '" + n.text + "' in the source schema" +
                        (scope_.source_id.empty() ? "" : " " + scope_.source_id));
    }
    for (size_t i = 0; i < scope_.new_features.size(); ++i) {
      if (scope_.new_features[i].name == n.text) {
        n.feature = i;
        new_read_.push_back(i);
        return;
      }
    }
    fail(n.start, "unknown feature '" + n.text + "' in the target schema" +
                      (scope_.target_id.empty() ? "" : " " + scope_.target_id));
  }

  void check(Node& n) {
    if (n.kind == Node::Kind::kBinary) {
      check_chain(n);
      return;
    }
    for (auto& kid : n.kids) {
      check(*kid);
      n.reads_old = n.reads_old || kid->reads_old;
    }
    n.reads_old = n.reads_old || (n.kind == Node::Kind::kRef && n.is_old);
    switch (n.kind) {
      case Node::Kind::kInt:
        n.type = ValueType::kInt;
        return;
      case Node::Kind::kBool:
        n.type = ValueType::kBool;
        return;
      case Node::Kind::kEnumLit:
        n.type = ValueType::kEnum;
        return;
      case Node::Kind::kRef:
        resolve(n);
        n.type = feature_of(n).type == FeatureType::kEnum ? ValueType::kEnum : ValueType::kInt;
        return;
      case Node::Kind::kUnary:
        need(*n.kids[0], n.text == "!" ? ValueType::kBool : ValueType::kInt, "'" + n.text + "'",
             "its operand");
        n.type = n.kids[0]->type;
        return;
      case Node::Kind::kCall:
        for (size_t i = 0; i < n.kids.size(); ++i) {
          need(*n.kids[i], ValueType::kInt, "'" + n.text + "'",
               "argument " + std::to_string(i + 1));
        }
        n.type = ValueType::kInt;
        return;
      case Node::Kind::kCond: {
        const Node& c = *n.kids[0];
        if (c.type != ValueType::kBool) {
          fail(c.start, std::string("the condition of '?:' must be a boolean, but it is ") +
                            type_phrase(c.type));
        }
        const ValueType a = n.kids[1]->type, b = n.kids[2]->type;
        if (a != b) {
          fail(n.offset, std::string("the branches of '?:' differ in type: ") + type_phrase(a) +
                             " and " + type_phrase(b));
        }
        n.type = a;
        return;
      }
      case Node::Kind::kBinary:
        check_binary(n);
        return;
    }
  }

  // A binary node and the binary nodes down its left spine, bottom-up in a loop; only the
  // right operands recurse (they nest by precedence level or by counted nesting).
  void check_chain(Node& top) {
    std::vector<Node*> spine;
    Node* leaf = &top;
    while (leaf->kind == Node::Kind::kBinary) {
      spine.push_back(leaf);
      leaf = leaf->kids[0].get();
    }
    check(*leaf);
    for (auto it = spine.rbegin(); it != spine.rend(); ++it) {
      Node& n = **it;
      check(*n.kids[1]);
      n.reads_old = n.kids[0]->reads_old || n.kids[1]->reads_old;
      check_binary(n);
    }
  }

  void check_binary(Node& n) {
    const Node& l = *n.kids[0];
    const Node& r = *n.kids[1];
    const std::string op = "'" + n.text + "'";
    if (n.text == "&&" || n.text == "||") {
      need(l, ValueType::kBool, op, "the left operand");
      need(r, ValueType::kBool, op, "the right operand");
      n.type = ValueType::kBool;
    } else if (n.text == "==" || n.text == "!=") {
      if (l.type != r.type) {
        fail(n.offset, op + " compares two integers, two booleans or two enums, got " +
                           type_phrase(l.type) + " and " + type_phrase(r.type));
      }
      if (l.type == ValueType::kEnum) check_enum_comparison(n);
      n.type = ValueType::kBool;
    } else if (n.text == "<" || n.text == "<=" || n.text == ">" || n.text == ">=") {
      need(l, ValueType::kInt, op, "the left operand");
      need(r, ValueType::kInt, op, "the right operand");
      n.type = ValueType::kBool;
    } else {
      need(l, ValueType::kInt, op, "the left operand");
      need(r, ValueType::kInt, op, "the right operand");
      n.type = ValueType::kInt;
    }
  }

  // docs/reference.md: an enum literal must be a value of the feature it is compared with.
  void check_enum_comparison(const Node& n) {
    std::vector<const Node*> features[2], literals[2];
    enum_leaves(*n.kids[0], features[0], literals[0]);
    enum_leaves(*n.kids[1], features[1], literals[1]);
    if (features[0].empty() && features[1].empty()) {
      fail(n.offset,
           "'" + n.text + "' compares enum literals only; one side must be an enum feature");
    }
    for (int side = 0; side < 2; ++side) {
      const auto& candidates = features[1 - side].empty() ? features[side] : features[1 - side];
      for (const Node* lit : literals[side]) {
        bool found = false;
        for (const Node* f : candidates) {
          const auto& values = feature_of(*f).values;
          if (std::find(values.begin(), values.end(), lit->text) != values.end()) found = true;
        }
        if (found) continue;
        std::string msg = "'" + lit->text + "' is not a value of ";
        for (size_t i = 0; i < candidates.size(); ++i) {
          if (i) msg += " or ";
          msg += operand_name(*candidates[i], "") + " (" + domain_text(feature_of(*candidates[i])) +
                 ")";
        }
        fail(lit->offset, msg);
      }
    }
  }

  std::string_view text_;
  const PredicateScope& scope_;
  std::vector<size_t> new_read_;
  std::vector<size_t> old_read_;
};

}  // namespace

void enum_leaves(const Node& n, std::vector<const Node*>& features,
                 std::vector<const Node*>& literals) {
  if (n.kind == Node::Kind::kCond) {
    enum_leaves(*n.kids[1], features, literals);
    enum_leaves(*n.kids[2], features, literals);
  } else if (n.kind == Node::Kind::kRef) {
    features.push_back(&n);
  } else {
    assert(n.kind == Node::Kind::kEnumLit);
    literals.push_back(&n);
  }
}

CheckedNames check(std::string_view text, Node& root, const PredicateScope& scope) {
  return Checker(text, scope).run(root);
}

}  // namespace qmigrate::detail
