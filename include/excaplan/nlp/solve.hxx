#pragma once
/// @file solve.hxx
/// @brief Definitions of solve.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/nlp/solve.cpp otherwise.

#include "excaplan/nlp/solve.hpp"

#include <algorithm>
#include <cctype>
#include <ostream>

namespace excaplan::nlp {

namespace detail {

/// The registry: one slot per Backend. A function-local static of an inline function is one
/// object in the whole program; it is constant-initialised, so registrations made during
/// static initialisation of other translation units find it ready.
EXCAPLAN_INLINE SolveFunction& backend_slot(Backend backend) noexcept {
  static SolveFunction slots[kBackendCount] = {};
  return slots[static_cast<int>(backend)];
}

}  // namespace detail

EXCAPLAN_INLINE std::ostream& operator<<(std::ostream& os, Backend backend) { return os << to_string(backend); }

EXCAPLAN_INLINE Backend parse_backend(const std::string& name) {
  std::string lower = name;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (lower == "ipopt") return Backend::ipopt;
  if (lower == "nlopt") return Backend::nlopt;
  excaplan::detail::raise("unknown NLP back end '" + name + "' (expected 'ipopt' or 'nlopt')");
}

EXCAPLAN_INLINE bool register_backend(Backend backend, SolveFunction solve) noexcept {
  detail::backend_slot(backend) = solve;
  return true;
}

EXCAPLAN_INLINE SolveFunction installed_backend(Backend backend) noexcept { return detail::backend_slot(backend); }

EXCAPLAN_INLINE bool is_available(Backend backend) noexcept { return detail::backend_slot(backend) != nullptr; }

EXCAPLAN_INLINE Result solve(Problem& problem, Backend backend, const Options& options) noexcept {
  if (const SolveFunction f = detail::backend_slot(backend)) return f(problem, options);
  Result result;
  try {
    result.status = Status::backend_error;
    result.backend = to_string(backend);
    result.message = std::string("NLP back end '") + to_string(backend) +
                     "' is not available: link excaplan::" + to_string(backend) + " (needs " +
                     (backend == Backend::ipopt ? "Ipopt" : "NLopt") + ") and include excaplan/" +
                     to_string(backend) + ".hpp";
  } catch (...) {
  }
  return result;
}

}  // namespace excaplan::nlp
