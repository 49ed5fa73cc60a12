// The predicate language (docs/reference.md, "Predicate language"): the compiler's entry points,
// gluing its stages (predicate_stages.h) together, and the helpers they share.
#include "relation/predicate.h"

#include <algorithm>
#include <memory>
#include <string>
#include <vector>

#include "relation/predicate_stages.h"

namespace qmigrate::detail {

int column_of(std::string_view text, size_t offset) {
  int column = 1;
  for (size_t i = 0; i < offset && i < text.size(); ++i) {
    // Count code points: skip UTF-8 continuation bytes.
    if ((static_cast<unsigned char>(text[i]) & 0xC0) != 0x80) ++column;
  }
  return column;
}

void fail_at(std::string_view text, size_t offset, std::string message) {
  throw PredicateError{column_of(text, offset), std::move(message)};
}

const char* type_phrase(ValueType t) {
  switch (t) {
    case ValueType::kInt:
      return "an integer";
    case ValueType::kBool:
      return "a boolean";
    case ValueType::kEnum:
      return "an enum";
  }
  return "?";
}

namespace {

constexpr Function kFunctions[] = {
    {"abs", 1, OpCode::kAbs},
    {"min", 2, OpCode::kMin},
    {"max", 2, OpCode::kMax},
    {"popcount", 1, OpCode::kPopcount},
    {"bit", 2, OpCode::kBit},
    {"lowest_bit", 1, OpCode::kLowestBit},
    {"highest_bit", 1, OpCode::kHighestBit},
};

CompiledPredicate compile(std::string_view text, const PredicateScope& scope,
                          bool require_boolean) {
  const NodePtr root = parse(text, lex(text));
  CheckedNames names = check(text, *root, scope);
  if (require_boolean && root->type != ValueType::kBool) {
    fail_at(text, root->start,
            std::string("a \"where\" predicate must be boolean, but this one is ") +
                type_phrase(root->type));
  }
  if (root->type == ValueType::kEnum) {
    fail_at(text, root->start, "the expression is an enum; compare it with '==' or '!='");
  }
  CompiledPredicate out;
  out.type = root->type;
  out.program = generate(text, *root, scope, names.new_read);
  out.new_features = std::move(names.new_read);
  out.old_features_read = std::move(names.old_read);
  return out;
}

// Calls visit(ref) for every old.X and new.X under `root`, with a worklist (a long `&&` or `+`
// chain is a deep left spine).
template <class Visit>
void for_each_ref(Node& root, const Visit& visit) {
  std::vector<Node*> pending{&root};
  while (!pending.empty()) {
    Node* n = pending.back();
    pending.pop_back();
    if (n->kind == Node::Kind::kRef) visit(*n);
    for (const NodePtr& kid : n->kids) pending.push_back(kid.get());
  }
}

size_t find_root(std::vector<size_t>& parent, size_t x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

// The top-level `&&` operands of a checked boolean tree, left to right (`a && b && c` is
// ((a && b) && c)).
std::vector<NodePtr> conjunction_of(NodePtr node) {
  std::vector<NodePtr> operands;
  while (node->kind == Node::Kind::kBinary && node->text == "&&") {
    operands.push_back(std::move(node->kids[1]));
    NodePtr left = std::move(node->kids[0]);
    node->kids.clear();  // the destructor walks its kids
    node = std::move(left);
  }
  operands.push_back(std::move(node));
  std::reverse(operands.begin(), operands.end());
  return operands;
}

}  // namespace

std::vector<PredicatePart> split_conjunction(std::string_view text, const PredicateScope& scope) {
  NodePtr node = parse(text, lex(text));
  check(text, *node, scope);
  if (node->type != ValueType::kBool) return {};
  std::vector<NodePtr> operands = conjunction_of(std::move(node));
  if (operands.size() < 2) return {};

  // Old features joined when an operand reads both; each operand's group is its first one's.
  const size_t old_count = scope.old_features.size();
  std::vector<size_t> parent(old_count);
  for (size_t f = 0; f < old_count; ++f) parent[f] = f;
  std::vector<std::vector<size_t>> reads(operands.size());
  std::vector<bool> read(old_count, false);
  for (size_t i = 0; i < operands.size(); ++i) {
    for_each_ref(*operands[i], [&](const Node& ref) {
      if (ref.is_old) reads[i].push_back(ref.feature);
    });
    for (size_t f : reads[i]) {
      read[f] = true;
      parent[find_root(parent, f)] = find_root(parent, reads[i][0]);
    }
  }
  if (std::find(read.begin(), read.end(), false) != read.end()) return {};
  // Groups in order of their smallest old feature.
  std::vector<size_t> group_of_root(old_count, SIZE_MAX);
  std::vector<std::vector<size_t>> group_features;
  for (size_t f = 0; f < old_count; ++f) {
    const size_t r = find_root(parent, f);
    if (group_of_root[r] == SIZE_MAX) {
      group_of_root[r] = group_features.size();
      group_features.emplace_back();
    }
    group_features[group_of_root[r]].push_back(f);
  }
  if (group_features.size() < 2) return {};
  size_t first_group = 0;  // where operands that read no old feature go
  for (size_t i = 0; i < operands.size(); ++i)
    if (!reads[i].empty()) {
      first_group = group_of_root[find_root(parent, reads[i][0])];
      break;
    }

  std::vector<NodePtr> trees(group_features.size());
  for (size_t i = 0; i < operands.size(); ++i) {
    const size_t g = reads[i].empty() ? first_group : group_of_root[find_root(parent, reads[i][0])];
    if (!trees[g]) {
      trees[g] = std::move(operands[i]);
      continue;
    }
    auto conjunction = std::make_unique<Node>();
    conjunction->kind = Node::Kind::kBinary;
    conjunction->text = "&&";
    conjunction->type = ValueType::kBool;
    conjunction->offset = operands[i]->offset;
    conjunction->start = trees[g]->start;
    conjunction->reads_old = trees[g]->reads_old || operands[i]->reads_old;
    conjunction->kids.push_back(std::move(trees[g]));
    conjunction->kids.push_back(std::move(operands[i]));
    trees[g] = std::move(conjunction);
  }

  std::vector<PredicatePart> parts(group_features.size());
  for (size_t g = 0; g < parts.size(); ++g) {
    PredicatePart& part = parts[g];
    part.old_features = group_features[g];
    std::vector<size_t> local(old_count, SIZE_MAX);
    std::vector<Feature> old_defs;
    for (size_t k = 0; k < part.old_features.size(); ++k) {
      local[part.old_features[k]] = k;
      old_defs.push_back(scope.old_features[part.old_features[k]]);
    }
    std::vector<size_t> new_read;
    for_each_ref(*trees[g], [&](Node& ref) {
      if (ref.is_old) {
        ref.feature = local[ref.feature];
      } else {
        new_read.push_back(ref.feature);
      }
    });
    std::sort(new_read.begin(), new_read.end());
    new_read.erase(std::unique(new_read.begin(), new_read.end()), new_read.end());
    PredicateScope part_scope = scope;
    part_scope.old_features = old_defs;
    part.predicate.type = ValueType::kBool;
    part.predicate.program = generate(text, *trees[g], part_scope, new_read);
    part.predicate.new_features = new_read;
    for (size_t k = 0; k < part.old_features.size(); ++k)
      part.predicate.old_features_read.push_back(k);
  }
  return parts;
}

std::vector<CompiledPredicate> conjunction_operands(std::string_view text,
                                                    const PredicateScope& scope) {
  NodePtr node = parse(text, lex(text));
  check(text, *node, scope);
  if (node->type != ValueType::kBool) return {};
  std::vector<NodePtr> operands = conjunction_of(std::move(node));
  if (operands.size() < 2) return {};
  std::vector<CompiledPredicate> compiled(operands.size());
  for (size_t i = 0; i < operands.size(); ++i) {
    std::vector<size_t> new_read, old_read;
    for_each_ref(*operands[i], [&](const Node& ref) {
      (ref.is_old ? old_read : new_read).push_back(ref.feature);
    });
    for (std::vector<size_t>* read : {&new_read, &old_read}) {
      std::sort(read->begin(), read->end());
      read->erase(std::unique(read->begin(), read->end()), read->end());
    }
    compiled[i].type = ValueType::kBool;
    compiled[i].program = generate(text, *operands[i], scope, new_read);
    compiled[i].new_features = std::move(new_read);
    compiled[i].old_features_read = std::move(old_read);
  }
  return compiled;
}

const Function* find_function(std::string_view name) {
  for (const Function& f : kFunctions) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

CompiledPredicate compile_expression(std::string_view text, const PredicateScope& scope) {
  return compile(text, scope, false);
}

CompiledPredicate compile_predicate(std::string_view text, const PredicateScope& scope) {
  return compile(text, scope, true);
}

}  // namespace qmigrate::detail
