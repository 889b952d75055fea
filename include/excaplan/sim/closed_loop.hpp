#pragma once
/// @file closed_loop.hpp
/// @brief The system of the paper's Fig. 2 in one loop: a reference x_r(t) (the global plan) →
///        local MPC every dt_mpc → FL-PID at the plant rate → plant with friction, FEE soil and
///        payload → momentum observer, whose estimate feeds both the MPC and the controller.
///
/// Information flow is the paper's: the MPC, the controller and the observer use the nominal
/// model (no payload) and the measured state only; the plant's disturbances reach them solely
/// through the observer's estimate.
///
/// The disturbance the observer should estimate is everything the nominal model misses:
/// Delta_nominal = M_0 qddot + h_0 − J_theta^T u, with qddot the plant's true acceleration and
/// M_0, h_0 the payload-free model. It equals the plant's logged Delta (friction, soil, end stops,
/// injected loads) plus the payload's weight and inertia, and is what `ClosedLoopSample::d`
/// reports.
///
/// The driver itself is a simulation harness: it keeps a log in memory (reserved up front) and
/// is not meant for a real-time thread; the components it drives are.

#include "excaplan/control/feedback_linearizing_pid.hpp"
#include "excaplan/control/reference_interpolator.hpp"
#include "excaplan/estimation/momentum_observer.hpp"
#include "excaplan/local/constraints.hpp"
#include "excaplan/local/local_planner.hpp"
#include "excaplan/local/reference.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

namespace excaplan {

/// @brief Settings of ClosedLoop.
struct ClosedLoopOptions {
  double dt_plant = 1e-3;  ///< plant, controller and observer step, s
  double dt_mpc = 0.02;    ///< local-planner period, s (also its stage length)
  local::LocalPlannerOptions local{};
  MomentumObserverOptions observer{};
  FeedbackLinearizingPidOptions controller{};
  /// Feed the observer's estimate to the MPC and the controller (false: both see zero).
  bool use_observer = true;
  /// Observer error statistics skip this initial transient, s.
  double observer_warmup = 0.5;
  /// Keep one log sample every this many plant steps (1: every step).
  int log_every = 1;
};

/// @brief One logged plant step (all at the start of the step).
struct ClosedLoopSample {
  double t = 0.0;
  Eigen::Vector4d q_theta, qdot_theta;      ///< true state
  Eigen::Vector4d q_L, qdot_L;              ///< true state in cylinder space
  Eigen::Vector4d u;                        ///< applied (saturated) actuator forces
  Eigen::Vector4d d;                        ///< true disturbance w.r.t. the nominal model (file comment)
  Eigen::Vector4d dh;                       ///< observer estimate Delta_hat
  Eigen::Vector4d q_L_global;               ///< global reference x_r(t), positions
  Eigen::Vector4d q_L_local;                ///< local-plan reference at t, positions
  Eigen::Vector3d tip, tip_global;          ///< tip in F_B (x, y, z) and its global reference
  double power = 0.0;                       ///< u^T qdot_L, W
  Eigen::Vector2d flow = Eigen::Vector2d::Zero();  ///< pump flows, m^3/s
  double payload_kg = 0.0;
  double mpc_solve_ms = -1.0;               ///< solve time when the MPC ran at this step, else -1
  bool saturated = false;
};

/// @brief Statistics of a run (issue 5's summary keys).
struct ClosedLoopStats {
  std::vector<double> mpc_solve_ms;  ///< every local-plan solve
  local::FamilyViolation max_violation;  ///< of the local plans (normalized, exact formulas)
  int mpc_calls = 0, mpc_not_solved = 0;
  /// Local plans the loop could not use (invalid input or a numerical failure): the controller
  /// then kept tracking the previous plan.
  int mpc_unusable = 0;
  long plant_steps = 0, saturated_steps = 0;
  double tip_square_error_sum = 0.0;
  long tip_samples = 0;
  double observer_error_square_sum = 0.0, disturbance_square_sum = 0.0;
  double simulated_time = 0.0, wall_time = 0.0;
  int plant_failures = 0;

  double tip_rms_error() const noexcept { return tip_samples ? std::sqrt(tip_square_error_sum / tip_samples) : 0.0; }
  double observer_rel_rms_error() const noexcept {
    return disturbance_square_sum > 0.0 ? std::sqrt(observer_error_square_sum / disturbance_square_sum) : 0.0;
  }
  double saturation_fraction() const noexcept { return plant_steps ? double(saturated_steps) / plant_steps : 0.0; }
  double realtime_factor() const noexcept { return wall_time > 0.0 ? simulated_time / wall_time : 0.0; }
  /// @brief Quantile q in [0, 1] of the MPC solve times, ms.
  double solve_ms_quantile(double q) const {
    if (mpc_solve_ms.empty()) return 0.0;
    std::vector<double> s = mpc_solve_ms;
    std::sort(s.begin(), s.end());
    const double pos = q * double(s.size() - 1);
    const std::size_t i = std::size_t(pos);
    const double f = pos - double(i);
    return i + 1 < s.size() ? s[i] * (1.0 - f) + s[i + 1] * f : s.back();
  }
  double solve_ms_mean() const {
    double sum = 0.0;
    for (double v : mpc_solve_ms) sum += v;
    return mpc_solve_ms.empty() ? 0.0 : sum / double(mpc_solve_ms.size());
  }
  double solve_ms_max() const {
    return mpc_solve_ms.empty() ? 0.0 : *std::max_element(mpc_solve_ms.begin(), mpc_solve_ms.end());
  }
};

/// @brief The closed loop of Fig. 2 around a plant the caller owns.
class ClosedLoop {
 public:
  using Options = ClosedLoopOptions;

  /// @param model the nominal model of planner, controller and observer (must outlive this)
  /// @param plant the simulated machine (must outlive this); its current state is the start
  /// @param reference the global reference (must outlive this, or be replaced)
  /// @throws excaplan::invalid_argument for inconsistent options.
  ClosedLoop(const Model& model, Plant& plant, const local::Reference& reference, const Options& options = Options{})
      : model_(&model), plant_(&plant), reference_(&reference), options_(checked(options)),
        planner_(model, reference, planner_options(options_)), observer_(model, options_.observer),
        controller_(model, options_.controller), interpolator_(model.linkage(), options_.local.horizon + 1),
        constraints_(model.limits()) {
    knots_.resize(8, options_.local.horizon + 1);
    inputs_.resize(4, options_.local.horizon);
    restart(plant.time());
  }

  /// @brief Starts the observer, controller and planner afresh at the plant's current state
  ///        (e.g. after the caller reset the plant for a new pass) with the plan clock at t.
  void restart(double t) {
    const Vector8d& x = plant_->measured_state();
    observer_.reset(x.head<4>(), x.tail<4>());
    controller_.reset();
    planner_.reset();
    interpolator_.clear();
    t_ = t;
    t_restart_ = t;
    steps_ = 0;
  }

  /// @brief Replaces the reference (the next pass's global plan).
  void set_reference(const local::Reference& reference) noexcept {
    reference_ = &reference;
    planner_.set_reference(reference);
  }

  /// @brief Runs until the plan clock reaches t_end; appends samples to `log` (if given) and
  ///        accumulates `stats`.
  void run(double t_end, ClosedLoopStats& stats, std::vector<ClosedLoopSample>* log = nullptr) {
    using Clock = std::chrono::steady_clock;
    const auto wall_start = Clock::now();
    const double t_begin = t_;
    const int mpc_every = std::max(1, int(std::lround(options_.dt_mpc / options_.dt_plant)));
    const int log_every = std::max(1, options_.log_every);
    if (log) log->reserve(log->size() + std::size_t((t_end - t_) / options_.dt_plant / log_every) + 2);

    while (t_ < t_end - 0.5 * options_.dt_plant) {
      const Vector8d measured = plant_->measured_state();
      const Eigen::Vector4d q = measured.head<4>(), qd = measured.tail<4>();
      const LinkageState<double> ls = model_->linkage().evaluate_angles(q);
      Vector8d x_L;
      x_L << ls.q_L, ls.dL_dtheta.cwiseProduct(qd);
      const Eigen::Vector4d dh = options_.use_observer ? observer_.estimate() : Eigen::Vector4d::Zero();

      double solve_ms = -1.0;
      if (steps_ % mpc_every == 0) {
        const Eigen::Vector4d dh_L = ls.dtheta_dL().cwiseProduct(dh);  // Delta_hat_L = J_L^T Delta_hat
        const local::LocalPlan& p = planner_.plan(t_, x_L, dh_L);
        solve_ms = 1e3 * p.solve_time;
        stats.mpc_solve_ms.push_back(solve_ms);
        ++stats.mpc_calls;
        if (p.status != solver::Status::solved) ++stats.mpc_not_solved;
        if (!p.usable()) {
          ++stats.mpc_unusable;  // keep tracking the previous plan
        } else {
          stats.max_violation.merge(p.violation);
          for (int k = 0; k <= p.horizon(); ++k) knots_.col(k) = p.states[std::size_t(k)];
          for (int k = 0; k < p.horizon(); ++k) inputs_.col(k) = p.v[std::size_t(k)];
          interpolator_.set_plan(p.t0, p.dt, knots_, inputs_);
        }
      }

      JointReference ref;
      const ReferenceStatus rs = interpolator_.joint(t_, ref);
      if (rs == ReferenceStatus::empty) {  // no plan yet: hold still
        ref.q = q;
        ref.qdot.setZero();
        ref.qddot.setZero();
      }
      const ControlOutput c = controller_.compute(q, qd, ref, dh, options_.dt_plant);
      const Vector8d x_true = plant_->state();
      const PlantStepResult r = plant_->step(c.u, options_.dt_plant);
      if (!r.ok()) ++stats.plant_failures;
      const DisturbanceLog& truth = plant_->true_disturbance();
      const Eigen::Vector4d d = nominal_disturbance(x_true, truth, r.u_applied);

      const Vector8d& next = plant_->measured_state();
      observer_.update(next.head<4>(), next.tail<4>(), r.u_applied, options_.dt_plant);

      // Statistics against the global reference and the true disturbance.
      const local::ReferencePoint g = reference_->evaluate(t_);
      const Eigen::Vector3d tip_global = tip_position_base(model_->geometry(), model_->joint_angles(g.q));
      const Eigen::Vector3d tip = tip_position_base(model_->geometry(), Eigen::Vector4d(x_true.head<4>()));
      stats.tip_square_error_sum += (tip - tip_global).squaredNorm();
      ++stats.tip_samples;
      if (t_ - t_restart_ >= options_.observer_warmup) {
        stats.observer_error_square_sum += (dh - d).squaredNorm();
        stats.disturbance_square_sum += d.squaredNorm();
      }
      ++stats.plant_steps;
      if (r.saturated) ++stats.saturated_steps;

      if (log && steps_ % log_every == 0) {
        ClosedLoopSample s;
        s.t = t_;
        s.q_theta = x_true.head<4>();
        s.qdot_theta = x_true.tail<4>();
        s.q_L = x_L.head<4>();
        s.qdot_L = x_L.tail<4>();
        s.u = r.u_applied;
        s.d = d;
        s.dh = dh;
        s.q_L_global = g.q;
        CylinderReference cref;
        interpolator_.cylinder(t_, cref);
        s.q_L_local = cref.q_L;
        s.tip = tip;
        s.tip_global = tip_global;
        s.power = r.u_applied.dot(x_L.tail<4>());
        s.flow = constraints_.flows(x_L.tail<4>());
        s.payload_kg = truth.payload_mass;
        s.mpc_solve_ms = solve_ms;
        s.saturated = r.saturated;
        log->push_back(s);
      }
      t_ += options_.dt_plant;
      ++steps_;
    }
    stats.simulated_time += t_ - t_begin;
    stats.wall_time += std::chrono::duration<double>(Clock::now() - wall_start).count();
  }

  double time() const noexcept { return t_; }
  const local::LocalPlanner& planner() const noexcept { return planner_; }
  const MomentumObserver& observer() const noexcept { return observer_; }
  const Options& options() const noexcept { return options_; }

 private:
  static Options checked(const Options& o) {
    if (!(std::isfinite(o.dt_plant) && o.dt_plant > 0.0)) detail::raise("ClosedLoop: dt_plant must be positive");
    if (!(std::isfinite(o.dt_mpc) && o.dt_mpc >= o.dt_plant)) detail::raise("ClosedLoop: dt_mpc must be >= dt_plant");
    const double ratio = o.dt_mpc / o.dt_plant;
    if (std::abs(ratio - std::round(ratio)) > 1e-9 * ratio)
      detail::raise("ClosedLoop: dt_mpc must be a whole multiple of dt_plant");
    return o;
  }
  static local::LocalPlannerOptions planner_options(const Options& o) {
    local::LocalPlannerOptions l = o.local;
    l.dt = o.dt_mpc;
    return l;
  }

  /// Delta w.r.t. the payload-free model over the step just taken, from the true state at its
  /// start (file comment): the plant's Delta plus M_0 qddot + h_0 − (M_p qddot + h_p).
  Eigen::Vector4d nominal_disturbance(const Vector8d& x, const DisturbanceLog& truth,
                                      const Eigen::Vector4d& u) const noexcept {
    if (truth.payload_mass <= 0.0) return truth.total;
    const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
    const JointDynamics& dyn = model_->joint_dynamics();
    const Eigen::Vector4d Jt_u = model_->linkage().evaluate_angles(q).dL_dtheta.cwiseProduct(u);
    const MassMatrixDerivatives<double> dp = dyn.mass_matrix_derivatives(q, truth.payload_mass);
    const Eigen::Vector4d qdd = dp.M.ldlt().solve(Jt_u + truth.total - JointDynamics::nonlinear_effects_from(dp, qd));
    const MassMatrixDerivatives<double> d0 = dyn.mass_matrix_derivatives(q, 0.0);
    return d0.M * qdd + JointDynamics::nonlinear_effects_from(d0, qd) - Jt_u;
  }

  const Model* model_;
  Plant* plant_;
  const local::Reference* reference_;
  Options options_;
  local::LocalPlanner planner_;
  MomentumObserver observer_;
  FeedbackLinearizingPid controller_;
  ReferenceInterpolator interpolator_;
  local::PhysicalConstraints constraints_;
  Eigen::Matrix<double, 8, Eigen::Dynamic> knots_;
  Eigen::Matrix<double, 4, Eigen::Dynamic> inputs_;
  double t_ = 0.0, t_restart_ = 0.0;
  long steps_ = 0;
};

}  // namespace excaplan
