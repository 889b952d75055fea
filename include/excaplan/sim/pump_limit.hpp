#pragma once
/// @file pump_limit.hpp
/// @brief What the two pumps can deliver: flow and power sharing of a load-sensing hydraulic
///        system, a limit of the simulated machine (Plant), unknown to the planners.
///
/// The demand of the valves is the cylinder velocity qdot_L the dynamics would produce. Its pump
/// flows are the formula of the MPC's flow rows (model/pump_flow.hpp), f_i = Σ_j A⁺_ij
/// max(qdot_j, 0) + A⁻_ij max(−qdot_j, 0): every motion draws pump flow (no regeneration).
/// When a pump cannot deliver its demand, the cylinders it feeds share its flow in proportion
/// to their demand: each gets the same fraction s_i = f_max,i / f_i of its speed, so the
/// pump runs exactly at f_max,i. A cylinder fed by both pumps (the boom on the default machine)
/// moves at the fraction of the more over-demanded pump; the other pump then shares what is left
/// among its other cylinders in the same way. The power limit acts likewise: when the power
/// u^T qdot_L of the shared motion exceeds p_max (the MPC's power row), the coordinates that do
/// positive work get one common fraction so that the power equals p_max. Fractions only
/// shrink speeds, so the power step leaves the flows within their limits. docs/plant.md says
/// how the plant realises these speeds.

#include "excaplan/common.hpp"
#include "excaplan/model/machine_parameters.hpp"

namespace excaplan {

/// @brief The speeds the pumps allow for one demand.
struct PumpShare {
  Eigen::Vector4d scale = Eigen::Vector4d::Ones();      ///< realised/demanded speed, each in (0, 1]
  Eigen::Vector2d demand_flow = Eigen::Vector2d::Zero();  ///< pump flows of the demand, m³/s
  Eigen::Vector2d flow = Eigen::Vector2d::Zero();         ///< pump flows of the realised speeds, m³/s
  double demand_power = 0.0;  ///< u^T qdot_L of the demand, W
  double power = 0.0;         ///< u^T qdot_L of the realised speeds, W
  bool flow_limited = false;  ///< a pump could not deliver the demand
  bool power_limited = false; ///< the power limit cut the (flow-shared) speeds
  bool limited() const noexcept { return flow_limited || power_limited; }
};

/// @brief Flow and power sharing of the two pumps (file comment), double only (plant side).
class PumpLimit {
 public:
  /// A demand within this relative margin of a limit is not limited (rounding of a shared flow).
  static constexpr double kTolerance = 1e-12;

  /// @brief The pumps of a machine's limits (pump areas, pump_flow_max, power_max).
  /// @throws excaplan::invalid_argument for non-positive flow or power limits or negative areas.
  explicit PumpLimit(const Limits& limits);

  /// @brief The realised fraction of each cylinder speed of the demand qdot_L under actuator
  ///        forces u. No allocation, no exception.
  PumpShare share(const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& u) const noexcept;

  /// @brief The pump flows f(qdot_L), m³/s.
  Eigen::Vector2d flows(const Eigen::Vector4d& qdot_L) const noexcept;

 private:
  // Pump i's area for coordinate j at velocity v (A⁺ extending, A⁻ retracting).
  double area(int i, int j, double v) const noexcept { return v >= 0.0 ? extend_(i, j) : retract_(i, j); }

  Eigen::Matrix<double, 2, 4> extend_, retract_;
  Eigen::Vector2d flow_max_;
  double power_max_ = 0.0;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/pump_limit.hxx"
#endif
