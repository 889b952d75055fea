#pragma once
/// @file feasibility_filter.hpp
/// @brief The last step of every local plan: a closed-loop rollout that moves each virtual
///        input v_k as little as possible onto the set where eq. (10) holds exactly.
///
/// Why: the AL-DDP returns the best iterate of its budget, and right after an active-set change
/// (a limit starts to bind) that iterate can still violate a limit by a few percent. The
/// controller must never be handed such a plan. At a stage, once x_k is known, every constraint
/// of eq. (10) that v_k decides is affine in v_k or convex piecewise-linear in it:
///   - force, u = M_L v + h_L - Delta_hat_L:   8 half-spaces;
///   - power, qdot^T u <= p_max:                1 half-space (qdot fixed at the stage);
///   - strokes of x_{k+1} = [q + dt qdot + dt^2/2 v; ...]: 6 half-spaces;
///   - exact pump flows of qdot_{k+1} = qdot + dt v: f_i = max over the sign patterns s of
///     sum_j a_ij(s_j) qdot_j, so one half-space per pump and pattern (the pattern of the
///     current point is always the binding one, so the rows are generated on demand).
/// The projection min ||v - v_des||_W^2 over that polytope (W = M_L: the smallest change of
/// kinetic-energy-weighted acceleration) is a 4-variable QP, solved exactly by the dual
/// active-set method of Goldfarb and Idnani (1983): it starts from v_des, which is feasible in
/// the common case and then costs one pass over the rows. v_des follows the solver's own
/// feedback, v_k + K_k (x_k - x_k^solver), so the filtered plan stays on the solver's plan
/// wherever that plan was feasible. A stage whose polytope is empty (a disturbance beyond the
/// force limits, a stroke that cannot be braked in one step) keeps the least-violating input
/// the method visited. Looking one step ahead only, the filter cannot foresee a limit; the
/// solver does that, the filter only removes its residual.
///
/// Everything is fixed-size: noexcept, allocation-free.

#include "excaplan/local/constraints.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::local {

/// @brief Projection of one stage's virtual input onto the exact constraints of eq. (10).
class FeasibilityFilter {
 public:
  /// @brief Outcome of one projection.
  struct StageResult {
    bool feasible = true;     ///< false: the stage's polytope is empty (least violation kept)
    bool changed = false;     ///< v differs from v_des
    double violation = 0.0;   ///< largest normalised violation of the stage at the returned v
    int passes = 0;           ///< active-set changes
  };

  /// @param constraints the normalised constraints (limits and their scales); kept by reference
  /// @param dt step of the plan, s
  FeasibilityFilter(const PhysicalConstraints& constraints, double dt) noexcept
      : c_(&constraints), dt_(dt) {}

  /// @brief Largest normalised violation of the rows that v decides at a stage (see the file
  ///        comment), from the model terms M_L and h = h_L - Delta_hat_L at x.
  double violation(const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v) const noexcept;

  /// @brief v = argmin ||v - v_des||^2_M over the stage's constraints (within `tolerance`,
  ///        normalised units).
  /// @param x state at the stage, [q_L; qdot_L]
  /// @param M M_L(x), symmetric positive definite
  /// @param h h_L(x) - Delta_hat_L: u = M v + h
  /// @param v_des the input to stay close to
  /// @param v the projected input (may alias nothing else)
  StageResult project(const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v_des, Eigen::Vector4d& v, double tolerance = 1e-9) const noexcept;

 private:
  static constexpr int kFixedRows = 15;  // 8 force, 1 power, 6 strokes
  static constexpr int kMaxPasses = 40;

  struct Row {
    Eigen::Vector4d a = Eigen::Vector4d::Zero();
    double b = 0.0;
    int id = -1;
  };

  static bool is_active(int id, const int* active, int q) noexcept;

  /// Row `id` as a.v <= b: fixed rows 0..14, then one flow row per pump with the sign pattern
  /// of qdot + dt v at the current v (its id encodes the pattern, so another pattern of the
  /// same pump is another row).
  void row(int id, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v, Row& r) const noexcept;

  void fixed_row(int id, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, Row& r) const noexcept;

  /// Sign pattern (bit j set: coordinate j extends) of qdot_{k+1} = qdot + dt v.
  int pattern_at(const Vector8d& x, const Eigen::Vector4d& v, int /*pump*/) const noexcept;

  /// (sum_j a_j(s_j) (qdot_j + dt v_j) - f_max) / f_max <= 0 for pump p and pattern `bits`.
  void flow_row(int p, int bits, const Vector8d& x, Row& r) const noexcept;

  /// Primal step z = H n and dual step r = N* n for the active normals N (q columns) in the
  /// metric Winv: N* = (N^T Winv N)^-1 N^T Winv, H = Winv (I - N N*).
  static void directions(const Eigen::Matrix4d& Winv, const Eigen::Matrix4d& N, int q, const Eigen::Vector4d& n, Eigen::Vector4d& z, double* rdual) noexcept;

  void finish(StageResult& res, const Eigen::Vector4d& best, double best_violation, const Eigen::Vector4d& v_des, Eigen::Vector4d& v, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h) const noexcept;

  const PhysicalConstraints* c_;
  double dt_;
};

}  // namespace excaplan::local

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/local/feasibility_filter.hxx"
#endif
