#pragma once
/// @file solve.hpp
/// @brief Run-time choice of the NLP back end through a registry. The core holds one
///        `solve()` and a table of back ends; each back end's header (excaplan/ipopt.hpp,
///        excaplan/nlopt.hpp) fills its slot when it is part of the program. No body here
///        depends on which components a translation unit was built with, so translation units
///        built with and without a component can be mixed in one program.

#include "excaplan/common.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/status.hpp"

#include <iosfwd>
#include <string>

namespace excaplan::nlp {

/// @brief NLP back ends.
enum class Backend { ipopt, nlopt };

/// @brief Number of Backend values.
inline constexpr int kBackendCount = 2;

/// @brief "ipopt" or "nlopt".
inline const char* to_string(Backend backend) noexcept {
  switch (backend) {
    case Backend::ipopt: return "ipopt";
    case Backend::nlopt: return "nlopt";
  }
  return "unknown";
}

/// @brief Streams to_string(backend).
std::ostream& operator<<(std::ostream& os, Backend backend);

/// @brief Backend from its name, case-insensitive ("ipopt", "nlopt"). Throws
/// excaplan::invalid_argument for anything else (set-up time misuse).
Backend parse_backend(const std::string& name);

/// @brief A back end's entry point.
using SolveFunction = Result (*)(Problem& problem, const Options& options) noexcept;

/// @brief Installs `solve` as the back end `backend` (the back-end headers do this for their
///        own; a program may install its own solver in a slot). Returns true.
bool register_backend(Backend backend, SolveFunction solve) noexcept;

/// @brief The back end installed in that slot (nullptr if none).
SolveFunction installed_backend(Backend backend) noexcept;

/// @brief True if a back end is installed in that slot.
bool is_available(Backend backend) noexcept;

/// @brief Solves `problem` with the chosen back end. A back end that is not part of the
/// program yields Status::backend_error with a message naming the missing component. Never
/// throws.
Result solve(Problem& problem, Backend backend, const Options& options = {}) noexcept;

}  // namespace excaplan::nlp

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/nlp/solve.hxx"
#endif
