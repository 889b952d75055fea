#pragma once
/// @file allocation_counter.hpp
/// @brief Counts heap allocations and deallocations for the real-time tests.
///
/// Include it in EXACTLY ONE translation unit per test executable (tests/<area>/ is one
/// executable): it defines the replaceable global operator new/delete, which may exist once per
/// program, so a second includer is a duplicate-symbol link error. Every replaceable form is
/// defined, on one allocator (std::malloc / std::aligned_alloc / std::free): Catch uses
/// new(std::nothrow), and any form left to the runtime pairs its allocator with ours, which
/// AddressSanitizer reports as an alloc-dealloc mismatch.
///
/// On glibc without AddressSanitizer it also interposes malloc/calloc/realloc/free: Eigen's
/// dynamic objects allocate through std::malloc, not operator new, and EIGEN_RUNTIME_NO_MALLOC
/// checks only through eigen_assert, which Release builds compile out. ASan owns malloc itself.
///
/// The counters are process-wide (every thread counts while any scope is alive).
///
/// Usage: { test::AllocationScope scope; real_time_call(); CHECK(scope.allocations() == 0); }
///
/// Another TU of the same executable may use the scopes too: it defines
/// EXCAPLAN_ALLOCATION_COUNTER_NO_REPLACEMENT before including this header, which then declares
/// the counters and AllocationScope only (the counters are inline variables, shared with the
/// TU that holds the replacements). It should check that the counter is live, i.e. that the
/// executable has such a TU.

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

// GCC says ASan with __SANITIZE_ADDRESS__, clang only through __has_feature.
#if defined(__SANITIZE_ADDRESS__)
#define EXCAPLAN_TEST_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define EXCAPLAN_TEST_UNDER_ASAN 1
#endif
#endif

#if defined(__GLIBC__) && !defined(EXCAPLAN_TEST_UNDER_ASAN)
#define EXCAPLAN_TEST_COUNTS_MALLOC 1
// glibc's own entry points, so that the replacements below neither recurse nor count twice.
extern "C" void* __libc_malloc(std::size_t);
extern "C" void* __libc_calloc(std::size_t, std::size_t);
extern "C" void* __libc_realloc(void*, std::size_t);
extern "C" void __libc_free(void*);
#else
#define EXCAPLAN_TEST_COUNTS_MALLOC 0
#endif

namespace excaplan::test {

/// Heap calls made while a scope was alive: running totals, or one scope's share.
struct HeapCounts {
  long allocations = 0;    ///< every allocation: operator new, and malloc/calloc/realloc
  long deallocations = 0;  ///< every release: operator delete, and free
  long malloc_calls = 0;   ///< the part of allocations made by malloc/calloc/realloc directly
  long free_calls = 0;     ///< the part of deallocations made by free directly
};

inline std::atomic<long> g_allocations{0};
inline std::atomic<long> g_deallocations{0};
inline std::atomic<long> g_malloc_calls{0};
inline std::atomic<long> g_free_calls{0};
// A depth, not a flag, so that a nested scope ending does not stop the outer one counting.
inline std::atomic<int> g_active_scopes{0};

inline void note(std::atomic<long>& counter) noexcept {
  if (g_active_scopes.load(std::memory_order_relaxed) > 0) counter.fetch_add(1, std::memory_order_relaxed);
}
inline void note_malloc() noexcept {
  note(g_allocations);
  note(g_malloc_calls);
}
inline void note_free(const void* p) noexcept {
  if (p == nullptr) return;  // releasing null touches no heap
  note(g_deallocations);
  note(g_free_calls);
}
inline HeapCounts heap_counts() noexcept {
  return {g_allocations.load(), g_deallocations.load(), g_malloc_calls.load(), g_free_calls.load()};
}

/// Counts the allocations and deallocations made while it is alive (or until stop()).
class AllocationScope {
 public:
  AllocationScope() noexcept : start_(heap_counts()) { g_active_scopes.fetch_add(1); }
  ~AllocationScope() { stop(); }
  AllocationScope(const AllocationScope&) = delete;
  AllocationScope& operator=(const AllocationScope&) = delete;

  /// Freezes the counts, so that reporting them (which may allocate) is not counted.
  void stop() noexcept {
    if (stopped_) return;
    end_ = heap_counts();
    g_active_scopes.fetch_sub(1);
    stopped_ = true;
  }
  HeapCounts counts() const noexcept {
    const HeapCounts e = stopped_ ? end_ : heap_counts();
    return {e.allocations - start_.allocations, e.deallocations - start_.deallocations,
            e.malloc_calls - start_.malloc_calls, e.free_calls - start_.free_calls};
  }
  long allocations() const noexcept { return counts().allocations; }
  long deallocations() const noexcept { return counts().deallocations; }

 private:
  HeapCounts start_, end_;
  bool stopped_ = false;
};

/// True when malloc itself is counted (not only operator new).
constexpr bool counts_malloc() { return EXCAPLAN_TEST_COUNTS_MALLOC != 0; }

/// True in an AddressSanitizer build, where ASan owns malloc and only operator new is counted.
constexpr bool under_asan() {
#if defined(EXCAPLAN_TEST_UNDER_ASAN)
  return true;
#else
  return false;
#endif
}

/// What one operator new and one malloc, each in its own scope, were counted as.
struct LivenessProbe {
  long by_new = 0;     ///< allocations counted for `new int`
  long by_malloc = 0;  ///< malloc calls counted for `std::malloc(64)`
};

/// Allocates once with new and once with malloc inside scopes. Through volatile pointers, so
/// that the compiler can neither drop the pairs nor call glibc's malloc directly.
inline LivenessProbe probe_liveness() {
  static int* volatile by_new = nullptr;
  static void* volatile by_malloc = nullptr;
  using MallocFunction = void* (*)(std::size_t);
  static volatile MallocFunction malloc_function = &std::malloc;
  LivenessProbe r;
  {
    AllocationScope scope;
    by_new = new int(7);
    scope.stop();
    r.by_new = scope.counts().allocations;
  }
  delete by_new;
  {
    AllocationScope scope;
    by_malloc = malloc_function(64);
    scope.stop();
    r.by_malloc = scope.counts().malloc_calls;
  }
  std::free(by_malloc);
  return r;
}

namespace allocation_counter_detail {
inline void* raw_malloc(std::size_t n) noexcept {
#if EXCAPLAN_TEST_COUNTS_MALLOC
  return __libc_malloc(n);
#else
  return std::malloc(n);
#endif
}
inline void raw_free(void* p) noexcept {
#if EXCAPLAN_TEST_COUNTS_MALLOC
  __libc_free(p);
#else
  std::free(p);
#endif
}
// new must return a unique pointer even for 0 bytes; aligned_alloc wants a multiple of the
// alignment.
inline void* allocate(std::size_t n) noexcept {
  note(g_allocations);
  return raw_malloc(n == 0 ? 1 : n);
}
inline void* allocate(std::size_t n, std::align_val_t a) noexcept {
  note(g_allocations);
  const auto al = static_cast<std::size_t>(a);
  return std::aligned_alloc(al, ((n == 0 ? 1 : n) + al - 1) / al * al);
}
inline void* or_throw(void* p) {
  if (p == nullptr) throw std::bad_alloc();
  return p;
}
inline void release(void* p) noexcept {
  if (p != nullptr) note(g_deallocations);
  raw_free(p);
}
}  // namespace allocation_counter_detail

}  // namespace excaplan::test

/// One TEST_CASE per executable that uses the counter (in the TU that holds the replacements):
/// the operator-new counter is live, and so is the malloc counter unless AddressSanitizer owns
/// malloc, which it says with a WARN. Outside ASan a malloc counter that is off (a libc other
/// than glibc) fails, since every `malloc_calls == 0` check of the executable would be vacuous.
/// Needs <catch2/catch.hpp>.
#define EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE(tags)                                                      \
  TEST_CASE("the allocation counter of this executable is live", tags) {                                   \
    const ::excaplan::test::LivenessProbe probe = ::excaplan::test::probe_liveness();                      \
    INFO("counted: " << probe.by_new << " for new, " << probe.by_malloc << " for malloc");                 \
    REQUIRE(probe.by_new == 1);                                                                            \
    if (::excaplan::test::under_asan()) {                                                                  \
      WARN("AddressSanitizer owns malloc: malloc/free are not counted in this build (only operator "      \
           "new/delete), so the malloc_calls == 0 checks hold vacuously here; the Release pass counts them"); \
    } else {                                                                                               \
      REQUIRE(::excaplan::test::counts_malloc());                                                          \
      REQUIRE(probe.by_malloc == 1);                                                                       \
    }                                                                                                      \
  }

#ifndef EXCAPLAN_ALLOCATION_COUNTER_NO_REPLACEMENT
namespace excaplan_heap = excaplan::test::allocation_counter_detail;

// Not inlined, so that GCC does not pair an inlined std::free with a call of operator new
// (-Wmismatched-new-delete).
[[gnu::noinline]] void* operator new(std::size_t n) { return excaplan_heap::or_throw(excaplan_heap::allocate(n)); }
[[gnu::noinline]] void* operator new[](std::size_t n) { return excaplan_heap::or_throw(excaplan_heap::allocate(n)); }
[[gnu::noinline]] void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  return excaplan_heap::allocate(n);
}
[[gnu::noinline]] void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return excaplan_heap::allocate(n);
}
[[gnu::noinline]] void* operator new(std::size_t n, std::align_val_t a) {
  return excaplan_heap::or_throw(excaplan_heap::allocate(n, a));
}
[[gnu::noinline]] void* operator new[](std::size_t n, std::align_val_t a) {
  return excaplan_heap::or_throw(excaplan_heap::allocate(n, a));
}
[[gnu::noinline]] void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return excaplan_heap::allocate(n, a);
}
[[gnu::noinline]] void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return excaplan_heap::allocate(n, a);
}

[[gnu::noinline]] void operator delete(void* p) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete[](void* p) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete(void* p, std::size_t) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete[](void* p, std::size_t) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete(void* p, const std::nothrow_t&) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete[](void* p, const std::nothrow_t&) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete(void* p, std::align_val_t) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete[](void* p, std::align_val_t) noexcept { excaplan_heap::release(p); }
[[gnu::noinline]] void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  excaplan_heap::release(p);
}
[[gnu::noinline]] void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  excaplan_heap::release(p);
}
[[gnu::noinline]] void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  excaplan_heap::release(p);
}
[[gnu::noinline]] void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  excaplan_heap::release(p);
}

#if EXCAPLAN_TEST_COUNTS_MALLOC
extern "C" void* malloc(std::size_t n) noexcept {
  excaplan::test::note_malloc();
  return __libc_malloc(n);
}
extern "C" void* calloc(std::size_t n, std::size_t size) noexcept {
  excaplan::test::note_malloc();
  return __libc_calloc(n, size);
}
extern "C" void* realloc(void* p, std::size_t n) noexcept {
  excaplan::test::note_malloc();
  return __libc_realloc(p, n);
}
// free too, so that a counted malloc has a counted release.
extern "C" void free(void* p) noexcept {
  excaplan::test::note_free(p);
  __libc_free(p);
}
#endif
#endif  // EXCAPLAN_ALLOCATION_COUNTER_NO_REPLACEMENT
