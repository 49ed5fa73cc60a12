// Internal: asks the kernel to back a large, not yet touched buffer with transparent huge pages
// (Linux; advice only, ignored elsewhere). Filling hundreds of MiB of fresh memory is dominated
// by page faults, which 2 MiB pages cut by a factor of 512.
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <type_traits>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace qmigrate::detail {

inline void advise_huge_pages(void* data, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr uintptr_t kHuge = uintptr_t{2} << 20;
  const auto start = reinterpret_cast<uintptr_t>(data);
  const uintptr_t first = (start + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t last = (start + bytes) & ~(kHuge - 1);
  if (last > first) (void)madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
#else
  (void)data;
  (void)bytes;
#endif
}

struct FreeDeleter {
  void operator()(void* data) const noexcept { std::free(data); }
};
template <class T>
using HugeArray = std::unique_ptr<T[], FreeDeleter>;

// An array of n T, not initialized (no page touched), in whole 2 MiB pages offered as huge
// pages: allocated apart, a buffer of a few MiB would otherwise have up to 2 MiB at each end in
// 4 KiB pages, whose first touch costs far more per byte on a VM.
template <class T>
HugeArray<T> huge_array(size_t n) {
  static_assert(std::is_trivial_v<T>);
  constexpr size_t kHuge = size_t{2} << 20;
  const size_t bytes = (n * sizeof(T) + kHuge - 1) / kHuge * kHuge;
  void* data = std::aligned_alloc(kHuge, bytes);
  if (data == nullptr) throw std::bad_alloc();
  advise_huge_pages(data, bytes);
  return HugeArray<T>(static_cast<T*>(data));
}

// Sizes `values` to n zeros, for a large buffer about to be filled: offers it huge pages,
// then faults its pages in on all threads of the current TBB arena (the kernel's zeroing of
// gigabytes is otherwise serial), before the vector is sized (which writes the zeros again,
// into pages already present). Filling ~100 MB of fresh memory is dominated by these faults.
template <class T>
void resize_fresh(std::vector<T>& values, size_t n) {
  values.reserve(n);
  auto* bytes = reinterpret_cast<unsigned char*>(values.data());
  const size_t size = n * sizeof(T);
  advise_huge_pages(bytes, size);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, size, size_t{1} << 21),
                    [&](const tbb::blocked_range<size_t>& r) {
                      std::memset(bytes + r.begin(), 0, r.size());  // raw storage, no objects
                    });
  values.resize(n);
}

}  // namespace qmigrate::detail
