#pragma once
/// @file ipopt_solver.hpp
/// @brief Ipopt back end (component excaplan::ipopt): solve_ipopt(Problem&, Options).
///
/// Written against Debian's Ipopt 3.11.9 (headers under coin/, MUMPS as linear solver).
/// Quiet by default (print_level 0, banner suppressed with `sb yes`, no console journal);
/// no ipopt.opt file is read. Never throws.

#include "excaplan/nlp/detail/finish.hpp"
#include "excaplan/nlp/detail/layout.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/solve.hpp"
#include "excaplan/nlp/status.hpp"

#include <Eigen/Core>

// Ipopt 3.11 headers define inline virtual defaults with unnamed-but-unused parameters,
// which trip -Wunused-parameter (-Wextra) when they are not seen as system headers.
// IpSmartPtr.hpp refuses to compile unless HAVE_CSTDDEF is set; Debian's ipopt.pc passes it
// in Cflags, but a consumer not using pkg-config would hit an #error.
#ifndef HAVE_CSTDDEF
#define HAVE_CSTDDEF
#endif
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#include <coin/IpIpoptApplication.hpp>
#include <coin/IpSolveStatistics.hpp>
#include <coin/IpTNLP.hpp>
#include <coin/IpoptConfig.h>
#pragma GCC diagnostic pop

#include <algorithm>
#include <cmath>
#include <exception>
#include <new>
#include <string>

namespace excaplan::nlp {

namespace detail {

/// @brief Ipopt's name of an ApplicationReturnStatus, e.g. "Solve_Succeeded".
inline const char* ipopt_status_name(Ipopt::ApplicationReturnStatus s) noexcept {
  switch (s) {
    case Ipopt::Solve_Succeeded: return "Solve_Succeeded";
    case Ipopt::Solved_To_Acceptable_Level: return "Solved_To_Acceptable_Level";
    case Ipopt::Infeasible_Problem_Detected: return "Infeasible_Problem_Detected";
    case Ipopt::Search_Direction_Becomes_Too_Small: return "Search_Direction_Becomes_Too_Small";
    case Ipopt::Diverging_Iterates: return "Diverging_Iterates";
    case Ipopt::User_Requested_Stop: return "User_Requested_Stop";
    case Ipopt::Feasible_Point_Found: return "Feasible_Point_Found";
    case Ipopt::Maximum_Iterations_Exceeded: return "Maximum_Iterations_Exceeded";
    case Ipopt::Restoration_Failed: return "Restoration_Failed";
    case Ipopt::Error_In_Step_Computation: return "Error_In_Step_Computation";
    case Ipopt::Maximum_CpuTime_Exceeded: return "Maximum_CpuTime_Exceeded";
    case Ipopt::Not_Enough_Degrees_Of_Freedom: return "Not_Enough_Degrees_Of_Freedom";
    case Ipopt::Invalid_Problem_Definition: return "Invalid_Problem_Definition";
    case Ipopt::Invalid_Option: return "Invalid_Option";
    case Ipopt::Invalid_Number_Detected: return "Invalid_Number_Detected";
    case Ipopt::Unrecoverable_Exception: return "Unrecoverable_Exception";
    case Ipopt::NonIpopt_Exception_Thrown: return "NonIpopt_Exception_Thrown";
    case Ipopt::Insufficient_Memory: return "Insufficient_Memory";
    case Ipopt::Internal_Error: return "Internal_Error";
  }
  return "unknown Ipopt status";
}

/// @brief Status claimed by Ipopt, before excaplan checks the violation itself.
/// Stop-at-tiny-step and feasible-point-found are "acceptable" claims: they stand only if
/// the point turns out feasible.
inline Status ipopt_claimed_status(Ipopt::ApplicationReturnStatus s) noexcept {
  switch (s) {
    case Ipopt::Solve_Succeeded: return Status::solved;
    case Ipopt::Solved_To_Acceptable_Level:
    case Ipopt::Search_Direction_Becomes_Too_Small:
    case Ipopt::Feasible_Point_Found: return Status::acceptable;
    case Ipopt::Infeasible_Problem_Detected: return Status::infeasible;
    case Ipopt::Maximum_Iterations_Exceeded: return Status::max_iterations;
    case Ipopt::Maximum_CpuTime_Exceeded: return Status::max_time;
    case Ipopt::Invalid_Number_Detected: return Status::evaluation_error;
    case Ipopt::Not_Enough_Degrees_Of_Freedom:
    case Ipopt::Invalid_Problem_Definition: return Status::invalid_problem;
    case Ipopt::User_Requested_Stop:  // only the wall-clock check stops; resolved by the caller
    case Ipopt::Diverging_Iterates:
    case Ipopt::Restoration_Failed:
    case Ipopt::Error_In_Step_Computation:
    case Ipopt::Invalid_Option:
    case Ipopt::Unrecoverable_Exception:
    case Ipopt::NonIpopt_Exception_Thrown:
    case Ipopt::Insufficient_Memory:
    case Ipopt::Internal_Error: return Status::backend_error;
  }
  return Status::backend_error;
}

/// @brief Ipopt's magnitude for "no bound" (nlp_upper_bound_inf defaults to 1e19).
inline constexpr double kIpoptInfinity = 1e20;

inline double to_ipopt_bound(double b) noexcept {
  return std::clamp(b, -kIpoptInfinity, kIpoptInfinity);
}

/// @brief TNLP over a Problem. Evaluations go straight into Ipopt's arrays through
/// Eigen::Map (no copies, no allocation); every output is checked for finiteness and every
/// exception is caught, so a failure is only ever a `false` returned to Ipopt.
class IpoptAdapter final : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  IpoptAdapter(Problem& problem, const ProblemLayout& layout, const Options& options,
               Result& result, Clock::time_point start)
      : problem_(problem), layout_(layout), options_(options), result_(result), start_(start) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = layout_.n;
    m = layout_.m;
    nnz_jac_g = layout_.jacobian_nonzeros;
    nnz_h_lag = layout_.has_hessian ? layout_.hessian_nonzeros : 0;
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l,
                       Number* g_u) override {
    for (Index i = 0; i < n; ++i) {
      x_l[i] = to_ipopt_bound(layout_.x_lower[i]);
      x_u[i] = to_ipopt_bound(layout_.x_upper[i]);
    }
    for (Index i = 0; i < m; ++i) {
      g_l[i] = to_ipopt_bound(layout_.g_lower[i]);
      g_u[i] = to_ipopt_bound(layout_.g_upper[i]);
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_L,
                          Number* z_U, Index m, bool init_lambda, Number* lambda) override {
    if (init_x) Eigen::Map<VectorXd>(x, n) = layout_.x0;
    // Only requested with warm_start_init_point yes, which solve_ipopt sets only when the
    // warm-start vectors have the right sizes.
    if (init_z) {
      Eigen::Map<VectorXd>(z_L, n) = options_.warm_start_bound_lower;
      Eigen::Map<VectorXd>(z_U, n) = options_.warm_start_bound_upper;
    }
    if (init_lambda) Eigen::Map<VectorXd>(lambda, m) = options_.warm_start_multipliers;
    return true;
  }

  bool eval_f(Index n, const Number* x, bool, Number& obj_value) override {
    ++result_.evaluations.objective;
    return guard([&] {
      return problem_.objective(Eigen::Map<const VectorXd>(x, n), obj_value) &&
             std::isfinite(obj_value);
    });
  }

  bool eval_grad_f(Index n, const Number* x, bool, Number* grad_f) override {
    ++result_.evaluations.gradient;
    return guard([&] {
      Eigen::Map<VectorXd> grad(grad_f, n);
      return problem_.gradient(Eigen::Map<const VectorXd>(x, n), grad) && finite(grad);
    });
  }

  bool eval_g(Index n, const Number* x, bool, Index m, Number* g) override {
    ++result_.evaluations.constraints;
    return guard([&] {
      Eigen::Map<VectorXd> gv(g, m);
      return problem_.constraints(Eigen::Map<const VectorXd>(x, n), gv) && finite(gv);
    });
  }

  bool eval_jac_g(Index n, const Number* x, bool, Index, Index nele_jac, Index* iRow,
                  Index* jCol, Number* values) override {
    if (values == nullptr) {  // structure query: copy the validated snapshot
      std::copy_n(layout_.jacobian_rows.data(), nele_jac, iRow);
      std::copy_n(layout_.jacobian_cols.data(), nele_jac, jCol);
      return true;
    }
    ++result_.evaluations.jacobian;
    return guard([&] {
      Eigen::Map<VectorXd> v(values, nele_jac);
      return problem_.jacobian_values(Eigen::Map<const VectorXd>(x, n), v) && finite(v);
    });
  }

  bool eval_h(Index n, const Number* x, bool, Number obj_factor, Index m, const Number* lambda,
              bool, Index nele_hess, Index* iRow, Index* jCol, Number* values) override {
    if (!layout_.has_hessian) return false;
    if (values == nullptr) {
      std::copy_n(layout_.hessian_rows.data(), nele_hess, iRow);
      std::copy_n(layout_.hessian_cols.data(), nele_hess, jCol);
      return true;
    }
    ++result_.evaluations.hessian;
    return guard([&] {
      Eigen::Map<VectorXd> v(values, nele_hess);
      return problem_.hessian_values(Eigen::Map<const VectorXd>(x, n), obj_factor,
                                     Eigen::Map<const VectorXd>(lambda, m), v) &&
             finite(v);
    });
  }

  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number* z_L,
                         const Number* z_U, Index m, const Number*, const Number* lambda,
                         Number obj_value, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    finalized_ = true;
    result_.x = Eigen::Map<const VectorXd>(x, n);
    result_.bound_multipliers_lower = Eigen::Map<const VectorXd>(z_L, n);
    result_.bound_multipliers_upper = Eigen::Map<const VectorXd>(z_U, n);
    result_.multipliers = Eigen::Map<const VectorXd>(lambda, m);
    result_.objective = obj_value;
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number,
                             Number, Number, Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    result_.iterations = iter;
    // Ipopt 3.11 has max_cpu_time only; the wall clock is what the planner budgets.
    if (std::isfinite(options_.max_time) && seconds_since(start_) > options_.max_time) {
      timed_out_ = true;
      return false;
    }
    return true;
  }

  bool finalized() const noexcept { return finalized_; }
  bool timed_out() const noexcept { return timed_out_; }
  const std::string& first_failure() const noexcept { return first_failure_; }

 private:
  template <typename F>
  bool guard(F&& evaluate) noexcept {
    bool ok = false;
    try {
      ok = evaluate();
      if (!ok) note_failure("a callback returned false or a non-finite value");
    } catch (const std::exception& e) {
      note_failure("a callback threw: ", e.what());
    } catch (...) {
      note_failure("a callback threw a non-standard exception");
    }
    return ok;
  }

  void note_failure(const char* what, const char* detail = "") noexcept {
    ++result_.evaluations.failed;
    if (first_failure_.empty()) {
      try {
        first_failure_ = std::string(what) + detail;
      } catch (...) {
      }
    }
  }

  Problem& problem_;
  const ProblemLayout& layout_;
  const Options& options_;
  Result& result_;
  Clock::time_point start_;
  bool finalized_ = false;
  bool timed_out_ = false;
  std::string first_failure_;
};

/// @brief Largest finite bound magnitude (at least 1), to cap Ipopt's relative bound
/// relaxation so that it cannot by itself push a point outside constraint_tolerance.
inline double largest_finite_bound(const ProblemLayout& layout) noexcept {
  double big = 1.0;
  auto scan = [&big](const VectorXd& v) {
    for (Eigen::Index i = 0; i < v.size(); ++i) {
      if (std::isfinite(v[i])) big = std::max(big, std::abs(v[i]));
    }
  };
  scan(layout.x_lower);
  scan(layout.x_upper);
  scan(layout.g_lower);
  scan(layout.g_upper);
  return big;
}

/// @brief Applies excaplan's options to Ipopt; returns the name of the first rejected one.
inline std::string set_ipopt_options(Ipopt::OptionsList& list, const Options& options,
                                     const ProblemLayout& layout) {
  bool ok = true;
  std::string rejected;
  auto check = [&](bool accepted, const std::string& name) {
    if (!accepted && ok) {
      ok = false;
      rejected = name;
    }
  };
  check(list.SetIntegerValue("print_level", std::clamp(options.print_level, 0, 12)), "print_level");
  check(list.SetStringValue("sb", "yes"), "sb");
  check(list.SetIntegerValue("max_iter", options.max_iterations), "max_iter");
  check(list.SetNumericValue("tol", options.tolerance), "tol");
  // Half of ours: Ipopt measures on relaxed bounds, excaplan re-measures on the original ones.
  const double ctol = 0.5 * options.constraint_tolerance;
  check(list.SetNumericValue("constr_viol_tol", ctol), "constr_viol_tol");
  check(list.SetNumericValue("acceptable_constr_viol_tol", ctol), "acceptable_constr_viol_tol");
  check(list.SetNumericValue("bound_relax_factor",
                             std::min(1e-8, 0.1 * options.constraint_tolerance /
                                                largest_finite_bound(layout))),
        "bound_relax_factor");
  if (std::isfinite(options.max_time))
    check(list.SetNumericValue("max_cpu_time", options.max_time), "max_cpu_time");
  if (!layout.has_hessian) {
    check(list.SetStringValue("hessian_approximation", "limited-memory"), "hessian_approximation");
    // The Sherman-Morrison default needs several MUMPS solves per iteration, the extended
    // augmented system one, and each call has a fixed cost (docs/design.md, Solver settings).
    check(list.SetStringValue("limited_memory_aug_solver", "extended"), "limited_memory_aug_solver");
  }
  if (options.warm_start && options.warm_start_multipliers.size() == layout.m &&
      options.warm_start_bound_lower.size() == layout.n &&
      options.warm_start_bound_upper.size() == layout.n) {
    check(list.SetStringValue("warm_start_init_point", "yes"), "warm_start_init_point");
    // Keep the warm point where it is instead of pushing it 1e-2 into the interior.
    check(list.SetNumericValue("warm_start_bound_push", 1e-9), "warm_start_bound_push");
    check(list.SetNumericValue("warm_start_slack_bound_push", 1e-9), "warm_start_slack_bound_push");
    check(list.SetNumericValue("warm_start_mult_bound_push", 1e-9), "warm_start_mult_bound_push");
    check(list.SetNumericValue("mu_init", 1e-6), "mu_init");
  }
  for (const auto& [name, value] : options.ipopt_string_options)
    check(list.SetStringValue(name, value), name);
  for (const auto& [name, value] : options.ipopt_integer_options)
    check(list.SetIntegerValue(name, value), name);
  for (const auto& [name, value] : options.ipopt_numeric_options)
    check(list.SetNumericValue(name, value), name);
  return rejected;
}

inline void solve_ipopt_impl(Problem& problem, const Options& options, Result& result,
                             Clock::time_point start) {
  ProblemLayout layout;
  std::string error = layout.prepare(problem);
  if (error.empty()) error = check_options(options);
  if (!error.empty()) {
    result.status = Status::invalid_problem;
    result.message = error;
    return;
  }

  // Without a console journal Ipopt cannot print anything, whatever goes wrong.
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app =
      new Ipopt::IpoptApplication(/*create_console_out=*/options.print_level > 0);
  app->RethrowNonIpoptException(false);
  const std::string rejected = set_ipopt_options(*app->Options(), options, layout);
  if (!rejected.empty()) {
    result.status = Status::backend_error;
    result.backend_code = Ipopt::Invalid_Option;
    result.backend_message = ipopt_status_name(Ipopt::Invalid_Option);
    result.message = "Ipopt rejected option '" + rejected + "'";
    return;
  }
  // "" = read no ipopt.opt from the working directory.
  Ipopt::ApplicationReturnStatus status = app->Initialize("");
  if (status != Ipopt::Solve_Succeeded) {
    result.status = Status::backend_error;
    result.backend_code = static_cast<int>(status);
    result.backend_message = ipopt_status_name(status);
    result.message = "Ipopt initialisation failed";
    return;
  }

  auto* adapter = new IpoptAdapter(problem, layout, options, result, start);
  Ipopt::SmartPtr<Ipopt::TNLP> tnlp = adapter;  // owns adapter
  status = app->OptimizeTNLP(tnlp);
  result.backend_code = static_cast<int>(status);
  result.backend_message = ipopt_status_name(status);
  if (!adapter->finalized()) result.x = layout.x0;

  VectorXd g;
  measure_final_point(problem, layout, result, g);

  Status claimed = ipopt_claimed_status(status);
  if (status == Ipopt::User_Requested_Stop && adapter->timed_out()) claimed = Status::max_time;
  // A breakdown after failed callbacks is most likely caused by them; definite verdicts
  // (infeasible, limits) stand.
  if (claimed == Status::backend_error && result.evaluations.failed > 0)
    claimed = Status::evaluation_error;
  settle_success(result, claimed, options.constraint_tolerance);
  if (result.message.empty() && result.status != Status::solved) {
    result.message = std::string("Ipopt returned ") + result.backend_message;
    if (!adapter->first_failure().empty()) result.message += "; " + adapter->first_failure();
  }
}

}  // namespace detail

/// @brief Solves `problem` with Ipopt. Exact Hessian if problem.has_hessian(), otherwise
/// limited-memory BFGS. Warm start: x from Problem::initial_guess, multipliers from
/// Options::warm_start_*. Status mapping of Ipopt's ApplicationReturnStatus:
/// Solve_Succeeded → solved; Solved_To_Acceptable_Level, Search_Direction_Becomes_Too_Small,
/// Feasible_Point_Found → acceptable; Infeasible_Problem_Detected → infeasible;
/// Maximum_Iterations_Exceeded → max_iterations; Maximum_CpuTime_Exceeded and the adapter's
/// wall-clock stop → max_time; Invalid_Number_Detected → evaluation_error;
/// Not_Enough_Degrees_Of_Freedom, Invalid_Problem_Definition → invalid_problem; all others
/// → backend_error, or evaluation_error if a callback failed during the run. A success claim
/// at a point whose re-measured violation exceeds Options::constraint_tolerance becomes
/// infeasible. Never throws.
inline Result solve_ipopt(Problem& problem, const Options& options = {}) noexcept {
  const auto start = detail::Clock::now();
  Result result;
  try {
    result.backend = "ipopt";
    result.backend_version = IPOPT_VERSION;
    detail::solve_ipopt_impl(problem, options, result, start);
  } catch (const Ipopt::IpoptException& e) {
    result.status = Status::backend_error;
    try {
      // 3.11's IpoptException is not a std::exception and has no ExceptionType() yet.
      result.message = "Ipopt exception: " + e.Message();
    } catch (...) {
    }
  } catch (const std::bad_alloc&) {
    result.status = Status::backend_error;
    result.message = "out of memory";
  } catch (const std::exception& e) {
    result.status = Status::backend_error;
    try {
      result.message = std::string("exception: ") + e.what();
    } catch (...) {
    }
  } catch (...) {
    result.status = Status::backend_error;
    result.message = "unknown exception";
  }
  result.solve_time = detail::seconds_since(start);
  return result;
}

namespace detail {
/// Fills the ipopt slot of the back-end registry (solve.hpp) in every program that includes
/// this header.
inline const bool ipopt_registered = register_backend(Backend::ipopt, &solve_ipopt);
}  // namespace detail

}  // namespace excaplan::nlp
