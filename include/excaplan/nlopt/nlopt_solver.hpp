#pragma once
/// @file nlopt_solver.hpp
/// @brief NLopt back end (component excaplan::nlopt): solve_nlopt(Problem&, Options), through
///        NLopt's C API (2.7). SLSQP by default, MMA or CCSAQ on request. Never throws.
///
/// The two-sided rows g_lower <= g(x) <= g_upper become NLopt's vector constraints
///   h(x) = g_i(x) - g_lower_i = 0                  for g_lower_i == g_upper_i,
///   c(x) = g_i(x) - g_upper_i <= 0, g_lower_i - g_i(x) <= 0   for each finite side,
/// with per-row tolerance Options::constraint_tolerance. g and its Jacobian are evaluated
/// once per point and shared by both vector constraints (NLopt asks for them separately).

#include "excaplan/nlp/detail/finish.hpp"
#include "excaplan/nlp/detail/layout.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/solve.hpp"
#include "excaplan/nlp/status.hpp"

#include <Eigen/Core>

#include <nlopt.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstring>
#include <exception>
#include <new>
#include <string>
#include <vector>

namespace excaplan::nlp {

namespace detail {

/// @brief Name of an nlopt_result, e.g. "NLOPT_XTOL_REACHED".
inline const char* nlopt_result_name(nlopt_result r) noexcept {
  switch (r) {
    case NLOPT_FAILURE: return "NLOPT_FAILURE";
    case NLOPT_INVALID_ARGS: return "NLOPT_INVALID_ARGS";
    case NLOPT_OUT_OF_MEMORY: return "NLOPT_OUT_OF_MEMORY";
    case NLOPT_ROUNDOFF_LIMITED: return "NLOPT_ROUNDOFF_LIMITED";
    case NLOPT_FORCED_STOP: return "NLOPT_FORCED_STOP";
    case NLOPT_SUCCESS: return "NLOPT_SUCCESS";
    case NLOPT_STOPVAL_REACHED: return "NLOPT_STOPVAL_REACHED";
    case NLOPT_FTOL_REACHED: return "NLOPT_FTOL_REACHED";
    case NLOPT_XTOL_REACHED: return "NLOPT_XTOL_REACHED";
    case NLOPT_MAXEVAL_REACHED: return "NLOPT_MAXEVAL_REACHED";
    case NLOPT_MAXTIME_REACHED: return "NLOPT_MAXTIME_REACHED";
    default: return "unknown NLopt result";
  }
}

inline nlopt_algorithm to_nlopt(NloptAlgorithm a) noexcept {
  switch (a) {
    case NloptAlgorithm::slsqp: return NLOPT_LD_SLSQP;
    case NloptAlgorithm::mma: return NLOPT_LD_MMA;
    case NloptAlgorithm::ccsaq: return NLOPT_LD_CCSAQ;
  }
  return NLOPT_LD_SLSQP;
}

/// @brief Owns an nlopt_opt.
class NloptHandle {
 public:
  NloptHandle(nlopt_algorithm algorithm, unsigned n) noexcept : opt_(nlopt_create(algorithm, n)) {}
  ~NloptHandle() { nlopt_destroy(opt_); }
  NloptHandle(const NloptHandle&) = delete;
  NloptHandle& operator=(const NloptHandle&) = delete;
  nlopt_opt get() const noexcept { return opt_; }

 private:
  nlopt_opt opt_;
};

/// @brief Callback state. All buffers are sized in the constructor; the callbacks only
/// write into them and into NLopt's arrays.
class NloptAdapter {
 public:
  NloptAdapter(Problem& problem, const ProblemLayout& layout, const Options& options,
               Result& result)
      : problem_(problem), layout_(layout), options_(options), result_(result) {
    const int m = layout.m;
    equality_of_row_.setConstant(m, -1);
    upper_of_row_.setConstant(m, -1);
    lower_of_row_.setConstant(m, -1);
    for (int i = 0; i < m; ++i) {
      if (layout.g_lower[i] == layout.g_upper[i]) {
        equality_of_row_[i] = num_equalities_++;
        equality_rows_.push_back(i);
      } else {
        if (std::isfinite(layout.g_upper[i])) {
          upper_of_row_[i] = num_inequalities_++;
          inequality_rows_.push_back(i);
          inequality_signs_.push_back(1.0);
        }
        if (std::isfinite(layout.g_lower[i])) {
          lower_of_row_[i] = num_inequalities_++;
          inequality_rows_.push_back(i);
          inequality_signs_.push_back(-1.0);
        }
      }
    }
    g_.setZero(m);
    jacobian_values_.setZero(layout.jacobian_nonzeros);
    g_point_.setZero(layout.n);
    jacobian_point_.setZero(layout.n);
  }

  int num_equalities() const noexcept { return num_equalities_; }
  int num_inequalities() const noexcept { return num_inequalities_; }
  void set_opt(nlopt_opt opt) noexcept { opt_ = opt; }
  bool iteration_limit_hit() const noexcept { return iteration_limit_hit_; }
  const std::string& first_failure() const noexcept { return first_failure_; }

  static double objective(unsigned n, const double* x, double* grad, void* data) noexcept {
    auto& self = *static_cast<NloptAdapter*>(data);
    if (grad != nullptr) {
      // One gradient per outer iteration: the (max_iterations + 1)-th is the last allowed.
      if (self.result_.evaluations.gradient > self.options_.max_iterations) {
        self.iteration_limit_hit_ = true;
        nlopt_force_stop(self.opt_);
        return HUGE_VAL;
      }
      ++self.result_.evaluations.gradient;
      self.result_.iterations = self.result_.evaluations.gradient - 1;
    }
    ++self.result_.evaluations.objective;
    double f = HUGE_VAL;
    const bool ok = self.guard([&] {
      const Eigen::Map<const VectorXd> xv(x, n);
      if (!self.problem_.objective(xv, f) || !std::isfinite(f)) return false;
      if (grad == nullptr) return true;
      Eigen::Map<VectorXd> gv(grad, n);
      return self.problem_.gradient(xv, gv) && finite(gv);
    });
    return ok ? f : HUGE_VAL;
  }

  static void equalities(unsigned m, double* out, unsigned n, const double* x, double* grad,
                         void* data) noexcept {
    auto& self = *static_cast<NloptAdapter*>(data);
    if (!self.ensure_constraints(x) || (grad != nullptr && !self.ensure_jacobian(x))) {
      std::fill_n(out, m, HUGE_VAL);
      return;
    }
    const auto& L = self.layout_;
    for (unsigned k = 0; k < m; ++k) {
      const int row = self.equality_rows_[k];
      out[k] = self.g_[row] - L.g_lower[row];
    }
    if (grad == nullptr) return;
    std::fill_n(grad, static_cast<std::size_t>(m) * n, 0.0);  // NLopt wants it dense, row-major
    for (int k = 0; k < L.jacobian_nonzeros; ++k) {
      const int e = self.equality_of_row_[L.jacobian_rows[k]];
      if (e >= 0) grad[static_cast<std::size_t>(e) * n + L.jacobian_cols[k]] += self.jacobian_values_[k];
    }
  }

  static void inequalities(unsigned m, double* out, unsigned n, const double* x, double* grad,
                           void* data) noexcept {
    auto& self = *static_cast<NloptAdapter*>(data);
    if (!self.ensure_constraints(x) || (grad != nullptr && !self.ensure_jacobian(x))) {
      std::fill_n(out, m, HUGE_VAL);
      return;
    }
    const auto& L = self.layout_;
    for (unsigned k = 0; k < m; ++k) {
      const int row = self.inequality_rows_[k];
      out[k] = self.inequality_signs_[k] > 0.0 ? self.g_[row] - L.g_upper[row]
                                               : L.g_lower[row] - self.g_[row];
    }
    if (grad == nullptr) return;
    std::fill_n(grad, static_cast<std::size_t>(m) * n, 0.0);
    for (int k = 0; k < L.jacobian_nonzeros; ++k) {
      const int row = L.jacobian_rows[k];
      const std::size_t col = static_cast<std::size_t>(L.jacobian_cols[k]);
      const double v = self.jacobian_values_[k];
      if (const int u = self.upper_of_row_[row]; u >= 0) grad[static_cast<std::size_t>(u) * n + col] += v;
      if (const int l = self.lower_of_row_[row]; l >= 0) grad[static_cast<std::size_t>(l) * n + col] -= v;
    }
  }

 private:
  // NLopt asks for equalities and inequalities separately at the same x (SLSQP: right after
  // the objective); evaluate g and its Jacobian once per point.
  bool same_point(const VectorXd& cached, const double* x) const noexcept {
    return std::memcmp(cached.data(), x, sizeof(double) * static_cast<std::size_t>(layout_.n)) == 0;
  }

  bool ensure_constraints(const double* x) noexcept {
    if (g_valid_ && same_point(g_point_, x)) return true;
    g_valid_ = false;
    g_point_ = Eigen::Map<const VectorXd>(x, layout_.n);
    ++result_.evaluations.constraints;
    g_valid_ = guard([&] { return problem_.constraints(g_point_, g_) && finite(g_); });
    return g_valid_;
  }

  bool ensure_jacobian(const double* x) noexcept {
    if (jacobian_valid_ && same_point(jacobian_point_, x)) return true;
    jacobian_valid_ = false;
    jacobian_point_ = Eigen::Map<const VectorXd>(x, layout_.n);
    ++result_.evaluations.jacobian;
    jacobian_valid_ = guard([&] {
      return problem_.jacobian_values(jacobian_point_, jacobian_values_) && finite(jacobian_values_);
    });
    return jacobian_valid_;
  }

  // NLopt has no "cannot evaluate here": stop the run and report evaluation_error.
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
    if (!ok) nlopt_force_stop(opt_);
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
  nlopt_opt opt_ = nullptr;

  int num_equalities_ = 0;
  int num_inequalities_ = 0;
  std::vector<int> equality_rows_;       // problem row of each equality
  std::vector<int> inequality_rows_;     // problem row of each inequality
  std::vector<double> inequality_signs_; // +1: g - g_upper <= 0, -1: g_lower - g <= 0
  VectorXi equality_of_row_, upper_of_row_, lower_of_row_;  // -1 where absent

  VectorXd g_, jacobian_values_, g_point_, jacobian_point_;
  bool g_valid_ = false;
  bool jacobian_valid_ = false;
  bool iteration_limit_hit_ = false;
  std::string first_failure_;
};

inline std::string nlopt_version_string(nlopt_algorithm algorithm) {
  int major = 0, minor = 0, bugfix = 0;
  nlopt_version(&major, &minor, &bugfix);
  std::string v = std::to_string(major) + "." + std::to_string(minor) + "." + std::to_string(bugfix);
  const char* name = nlopt_algorithm_to_string(algorithm);  // e.g. "LD_SLSQP"
  if (name != nullptr) v += std::string(" ") + name;
  return v;
}

inline void solve_nlopt_impl(Problem& problem, const Options& options, Result& result) {
  const nlopt_algorithm algorithm = to_nlopt(options.nlopt_algorithm);
  result.backend_version = nlopt_version_string(algorithm);

  ProblemLayout layout;
  std::string error = layout.prepare(problem);
  if (error.empty()) error = check_options(options);
  if (!error.empty()) {
    result.status = Status::invalid_problem;
    result.message = error;
    return;
  }

  NloptAdapter adapter(problem, layout, options, result);
  if (adapter.num_equalities() > 0 && options.nlopt_algorithm != NloptAlgorithm::slsqp) {
    result.status = Status::invalid_problem;
    result.message = std::string("NLopt ") + to_string(options.nlopt_algorithm) +
                     " does not support equality constraints (" +
                     std::to_string(adapter.num_equalities()) + " rows); use slsqp";
    return;
  }

  NloptHandle handle(algorithm, static_cast<unsigned>(layout.n));
  nlopt_opt opt = handle.get();
  if (opt == nullptr) {
    result.status = Status::backend_error;
    result.message = "nlopt_create failed";
    return;
  }
  adapter.set_opt(opt);

  auto fail_setup = [&](nlopt_result r, const char* what) {
    result.status = r == NLOPT_INVALID_ARGS ? Status::invalid_problem : Status::backend_error;
    result.backend_code = static_cast<int>(r);
    result.backend_message = nlopt_result_name(r);
    result.message = std::string(what) + " failed";
    if (const char* m = nlopt_get_errmsg(opt)) result.message += std::string(": ") + m;
  };
  nlopt_result r = nlopt_set_min_objective(opt, &NloptAdapter::objective, &adapter);
  if (r < 0) return fail_setup(r, "nlopt_set_min_objective");
  // NLopt takes +-HUGE_VAL (= +-infinity) as "no bound".
  if ((r = nlopt_set_lower_bounds(opt, layout.x_lower.data())) < 0)
    return fail_setup(r, "nlopt_set_lower_bounds");
  if ((r = nlopt_set_upper_bounds(opt, layout.x_upper.data())) < 0)
    return fail_setup(r, "nlopt_set_upper_bounds");
  const int most_rows = std::max(adapter.num_equalities(), adapter.num_inequalities());
  const std::vector<double> tolerances(static_cast<std::size_t>(std::max(most_rows, 1)),
                                       options.constraint_tolerance);
  if (adapter.num_equalities() > 0 &&
      (r = nlopt_add_equality_mconstraint(opt, static_cast<unsigned>(adapter.num_equalities()),
                                          &NloptAdapter::equalities, &adapter,
                                          tolerances.data())) < 0)
    return fail_setup(r, "nlopt_add_equality_mconstraint");
  if (adapter.num_inequalities() > 0 &&
      (r = nlopt_add_inequality_mconstraint(opt, static_cast<unsigned>(adapter.num_inequalities()),
                                            &NloptAdapter::inequalities, &adapter,
                                            tolerances.data())) < 0)
    return fail_setup(r, "nlopt_add_inequality_mconstraint");
  nlopt_set_ftol_rel(opt, options.tolerance);
  nlopt_set_xtol_rel(opt, options.tolerance);
  // Backstop only; the iteration limit proper is enforced by counting gradients.
  const long long backstop = 50LL * (static_cast<long long>(options.max_iterations) + 1) + 100;
  nlopt_set_maxeval(opt, static_cast<int>(std::min<long long>(backstop, INT_MAX)));
  if (std::isfinite(options.max_time)) nlopt_set_maxtime(opt, options.max_time);

  // nlopt_optimize rejects a start outside the bounds (NLOPT_INVALID_ARGS).
  VectorXd x = layout.x0.cwiseMax(layout.x_lower).cwiseMin(layout.x_upper);
  double f = HUGE_VAL;
  r = nlopt_optimize(opt, x.data(), &f);
  result.backend_code = static_cast<int>(r);
  result.backend_message = nlopt_result_name(r);
  if (const char* m = nlopt_get_errmsg(opt)) result.backend_message += std::string(": ") + m;

  result.x = x;  // NLopt returns the best point it saw (feasible ones preferred)
  if (std::isfinite(f)) result.objective = f;
  VectorXd g;
  measure_final_point(problem, layout, result, g);
  const bool feasible = result.max_violation() <= options.constraint_tolerance;

  Status claimed = Status::backend_error;
  switch (r) {
    case NLOPT_SUCCESS:
    case NLOPT_STOPVAL_REACHED:
    case NLOPT_FTOL_REACHED:
    case NLOPT_XTOL_REACHED: claimed = Status::solved; break;
    // SLSQP often ends here next to the optimum; it stands only if the point is feasible.
    case NLOPT_ROUNDOFF_LIMITED: claimed = Status::acceptable; break;
    case NLOPT_MAXEVAL_REACHED: claimed = Status::max_iterations; break;
    case NLOPT_MAXTIME_REACHED: claimed = Status::max_time; break;
    case NLOPT_FORCED_STOP:
      claimed = adapter.iteration_limit_hit() ? Status::max_iterations
                : result.evaluations.failed > 0 ? Status::evaluation_error
                                                : Status::backend_error;
      break;
    case NLOPT_INVALID_ARGS: claimed = Status::invalid_problem; break;
    // SLSQP's "inequality constraints incompatible" lands here (with a misleading errmsg):
    // NLopt cannot prove infeasibility, so an infeasible end point is the best evidence.
    case NLOPT_FAILURE: claimed = feasible ? Status::backend_error : Status::infeasible; break;
    default: claimed = Status::backend_error; break;
  }
  settle_success(result, claimed, options.constraint_tolerance);
  if (result.message.empty() && result.status != Status::solved) {
    result.message = "NLopt returned " + result.backend_message;
    if (!adapter.first_failure().empty()) result.message += "; " + adapter.first_failure();
  }
}

}  // namespace detail

/// @brief Solves `problem` with NLopt (Options::nlopt_algorithm, SLSQP by default) using
/// exact gradients. Status: success codes (SUCCESS/STOPVAL/FTOL/XTOL) → solved,
/// ROUNDOFF_LIMITED → acceptable, but either only if the re-measured violation is within
/// Options::constraint_tolerance (else infeasible); MAXEVAL and the gradient-count limit →
/// max_iterations; MAXTIME → max_time; FORCED_STOP after a failed callback →
/// evaluation_error; INVALID_ARGS → invalid_problem; FAILURE → infeasible at an infeasible
/// end point, else backend_error; OUT_OF_MEMORY → backend_error. The Hessian is never used;
/// multipliers are not available. Never throws.
inline Result solve_nlopt(Problem& problem, const Options& options = {}) noexcept {
  const auto start = detail::Clock::now();
  Result result;
  try {
    result.backend = "nlopt";
    detail::solve_nlopt_impl(problem, options, result);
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
/// Fills the nlopt slot of the back-end registry (solve.hpp) in every program that includes
/// this header.
inline const bool nlopt_registered = register_backend(Backend::nlopt, &solve_nlopt);
}  // namespace detail

}  // namespace excaplan::nlp
